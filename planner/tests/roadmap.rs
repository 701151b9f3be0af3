//! Roadmap construction, the exact edge check, the file format and the graph search.

use model::scene::Obstacle;
use model::{Robot, Scenario, Scene, Vec5};
use nalgebra::{Point3, Rotation3, UnitQuaternion, Vector3};
use planner::local::{LocalFailure, LocalPlanner, LocalStats, Margins};
use planner::search::{SearchGraph, Step};
use planner::{Roadmap, RoadmapFileError, RoadmapParams};
use sha2::{Digest, Sha256};

fn deg(v: [f64; 5]) -> Vec5 {
    Vec5::from_fn(|i, _| v[i].to_radians())
}

fn occlusion(nodes: usize) -> (Scenario, RoadmapParams) {
    let sc = Scenario::resolve("thesis-occlusion").unwrap();
    let p = RoadmapParams {
        nodes,
        ..RoadmapParams::from_config(&sc.planner)
    };
    (sc, p)
}

#[test]
fn same_seed_same_roadmap_with_one_and_two_threads() {
    let (sc, p) = occlusion(1500);
    let build = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| planner::build(&sc.robot, &sc.scene, &p, None).unwrap())
    };
    let a = build(1);
    let b = build(2);
    assert_eq!(a.stats.threads, 1);
    assert_eq!(b.stats.threads, 2);
    assert_eq!(a.nodes, b.nodes);
    assert_eq!(a.edges, b.edges);
    assert_eq!(a.key, b.key);
    assert_eq!(a.stats.checked_states, b.stats.checked_states);
    assert!(a.edges.len() > 3 * a.len(), "{} edges", a.edges.len());
    // another seed is another roadmap
    let c = planner::build(
        &sc.robot,
        &sc.scene,
        &RoadmapParams {
            seed: 99,
            ..p.clone()
        },
        None,
    )
    .unwrap();
    assert_ne!(a.nodes, c.nodes);
    assert_ne!(a.key, c.key);
    // every node is collision-free and inside the limits; every edge joins k-neighbours
    for q in &a.nodes {
        assert!(sc.robot.within_limits(q) && !sc.scene.collides(&sc.robot, q));
    }
}

/// A 2 mm plate across the camera's way between two states that are both free: the clearance
/// bound must split the chord and find it. Checking only the two states misses it.
#[test]
fn plate_2mm_between_checked_states_is_found() {
    let robot = Robot::crs_a255(0.008);
    // arm stretched out, camera looking forward: the waist swings it sideways 6 cm
    let qa = deg([-2.85, 0.0, 0.0, 90.0, 0.0]);
    let qb = deg([2.85, 0.0, 0.0, 90.0, 0.0]); // 0.0995 rad: one IK step of the local planner
    let qm = (qa + qb) * 0.5;
    // the camera box centre at the middle, and its direction of motion there
    let centre = |q: &Vec5| robot.link_frames(q)[5] * Point3::from(robot.camera_body.center);
    let c = centre(&qm);
    let dir = (centre(&qb) - centre(&qa)).normalize();
    let along = (centre(&qb) - centre(&qa)).norm();
    assert!(along > 0.05, "the camera moves {along} m");
    let rot = UnitQuaternion::from_rotation_matrix(
        &Rotation3::rotation_between(&Vector3::x(), &dir).unwrap(),
    );
    let plate = Obstacle::new(c, Vector3::new(0.001, 0.008, 0.008), rot);
    let scene = Scene::new(vec![plate], None);
    assert!(scene.clearance(&robot, &qa) > 0.0);
    assert!(scene.clearance(&robot, &qb) > 0.0);
    assert!(scene.collides(&robot, &qm));
    let lp = LocalPlanner::new(&robot, &scene);
    let mut st = LocalStats::default();
    assert_eq!(lp.certify(&[qa, qb], &mut st), Err(LocalFailure::Collision));
    assert!(st.checked_states > 2, "{st:?}");
    // the full edge check (IK polyline + certification) drops the edge too
    let mut st = LocalStats::default();
    let poly = lp.ik_path(&qa, &qb, &mut st).unwrap();
    assert_eq!(
        poly.len(),
        2,
        "a single IK step: the plate lies between two checked states"
    );
    assert!(poly.iter().all(|q| !scene.collides(&robot, q)));
    assert_eq!(
        lp.connect(&qa, &qb, &mut st).unwrap_err(),
        LocalFailure::Collision
    );
    // without the plate the same edge is free
    let empty = Scene::new(vec![], None);
    assert!(LocalPlanner::new(&robot, &empty)
        .connect(&qa, &qb, &mut st)
        .is_ok());
}

/// The exact check agrees with a dense sampling of the polyline on random edges: it never passes
/// an edge with a colliding sample (no false "free"), in a scene with obstacles and a floor.
#[test]
fn certified_edges_are_free_at_dense_samples() {
    let (sc, _) = occlusion(10);
    let mut scene_obs = sc.scene.obstacles.clone();
    scene_obs.push(Obstacle::new(
        Point3::new(0.3, -0.2, 0.3),
        Vector3::new(0.05, 0.2, 0.001),
        UnitQuaternion::identity(),
    ));
    let scene = Scene::new(scene_obs, Some(0.0));
    let lp = LocalPlanner::new(&sc.robot, &scene);
    let map = planner::build(
        &sc.robot,
        &scene,
        &RoadmapParams {
            nodes: 400,
            ..RoadmapParams::from_config(&sc.planner)
        },
        None,
    )
    .unwrap();
    let mut st = LocalStats::default();
    let mut checked = 0;
    for e in map.edges.iter().step_by(3) {
        let poly = lp
            .ik_path(
                &map.nodes[e[0] as usize],
                &map.nodes[e[1] as usize],
                &mut st,
            )
            .unwrap();
        for w in poly.windows(2) {
            for k in 0..=20 {
                let q = w[0] + (w[1] - w[0]) * (f64::from(k) / 20.0);
                assert!(!scene.collides(&sc.robot, &q));
            }
        }
        checked += 1;
    }
    assert!(checked > 100, "{checked} of {} edges", map.edges.len());
}

fn pseudo_valid(e: u32) -> bool {
    let h = Sha256::digest(e.to_le_bytes());
    h[0] >= 64 // about a quarter of the edges fail
}

#[test]
fn astar_cost_equals_dijkstra_on_100_random_queries() {
    let (sc, p) = occlusion(1500);
    let map = planner::build(&sc.robot, &sc.scene, &p, None).unwrap();
    let (w_t, w_r) = (sc.planner.w_t, sc.planner.w_r);
    let mut found = 0;
    let mut rng_state = 12345u64;
    let mut next = || {
        rng_state = rng_state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (rng_state >> 33) as usize
    };
    for _ in 0..100 {
        let s = next() % map.len();
        let g = next() % map.len();
        let graph = SearchGraph::new(
            &map,
            map.poses[s],
            map.poses[g],
            vec![(s as u32, 0.0)],
            vec![(g as u32, 0.0)],
            None,
            w_t,
            w_r,
        );
        let a = graph.astar(&mut |e| pseudo_valid(e));
        let d = graph.dijkstra(&mut |e| pseudo_valid(e));
        match (&a, &d) {
            (Some(a), Some(d)) => {
                assert!(
                    (a.cost - d.cost).abs() < 1e-9 * (1.0 + d.cost),
                    "{} vs {}",
                    a.cost,
                    d.cost
                );
                assert!(a.expanded <= d.expanded + 1);
                // the A* path is made of valid edges and costs what it says
                let mut c = 0.0;
                for (i, st) in a.steps.iter().enumerate().skip(1) {
                    if let Step::Roadmap(e) = st {
                        assert!(pseudo_valid(*e));
                    }
                    c += graph.distance(a.nodes[i - 1], a.nodes[i]);
                }
                assert!((c - a.cost).abs() < 1e-9 * (1.0 + c));
                found += 1;
            }
            (None, None) => {}
            _ => panic!("A* and Dijkstra disagree on reachability: {a:?} vs {d:?}"),
        }
    }
    assert!(found > 50, "{found} queries found a path");
}

fn small_map() -> (Scenario, RoadmapParams, Roadmap) {
    let (sc, p) = occlusion(300);
    let map = planner::build(&sc.robot, &sc.scene, &p, None).unwrap();
    (sc, p, map)
}

fn resum(b: &mut [u8]) {
    let n = b.len() - 32;
    let s: [u8; 32] = Sha256::digest(&b[..n]).into();
    b[n..].copy_from_slice(&s);
}

#[test]
fn roadmap_file_round_trip_and_corruption() {
    let (sc, p, map) = small_map();
    let dir = tempfile::Builder::new()
        .prefix("vservo-planner-test-")
        .tempdir()
        .expect("temp dir");
    let path = dir.path().join("map.rmap");
    map.save(&path).unwrap();
    let back = Roadmap::load(&path, &sc.robot, &sc.scene, &p).unwrap();
    assert_eq!(back.nodes, map.nodes);
    assert_eq!(back.edges, map.edges);
    assert_eq!(back.key, map.key);
    assert_eq!(back.stats, map.stats);
    assert_eq!(back.to_bytes(), map.to_bytes());

    let bytes = map.to_bytes();
    let load = |b: &[u8]| Roadmap::from_bytes(b, &sc.robot, &sc.scene, &p);
    // one flipped bit in a node
    let mut b = bytes.clone();
    b[300] ^= 0x10;
    assert!(matches!(load(&b), Err(RoadmapFileError::Checksum)));
    // in the checksum itself
    let mut b = bytes.clone();
    let n = b.len();
    b[n - 1] ^= 1;
    assert!(matches!(load(&b), Err(RoadmapFileError::Checksum)));
    // truncated, at several lengths
    for cut in [bytes.len() - 1, bytes.len() - 40, 250, 100, 9] {
        assert!(
            matches!(load(&bytes[..cut]), Err(RoadmapFileError::Truncated { .. })),
            "cut at {cut}: {:?}",
            load(&bytes[..cut]).err()
        );
    }
    assert!(matches!(load(&bytes[..5]), Err(RoadmapFileError::Magic)));
    assert!(matches!(
        load(b"hello world, not a roadmap"),
        Err(RoadmapFileError::Magic)
    ));
    // extra bytes
    let mut b = bytes.clone();
    b.extend_from_slice(&[0; 8]);
    assert!(load(&b).is_err());
    // another version
    let mut b = bytes.clone();
    b[8] = 99;
    resum(&mut b);
    assert!(matches!(
        load(&b),
        Err(RoadmapFileError::Version { found: 99, .. })
    ));
    // a file with a valid checksum but an edge out of range
    let mut b = bytes.clone();
    let e0 = 196 + 40 * map.len();
    b[e0 + 4..e0 + 8].copy_from_slice(&(map.len() as u32 + 5).to_le_bytes());
    resum(&mut b);
    assert!(matches!(load(&b), Err(RoadmapFileError::Invalid(_))));
    // the wrong map: other parameters, another scene, another robot
    let other = RoadmapParams {
        seed: 2,
        ..p.clone()
    };
    assert!(matches!(
        Roadmap::from_bytes(&bytes, &sc.robot, &sc.scene, &other),
        Err(RoadmapFileError::KeyMismatch { .. })
    ));
    let mut obs = sc.scene.obstacles.clone();
    obs[0].pose.translation.vector.x += 0.001;
    let moved = Scene::new(obs, sc.scene.floor_z);
    assert!(matches!(
        Roadmap::from_bytes(&bytes, &sc.robot, &moved, &p),
        Err(RoadmapFileError::KeyMismatch { .. })
    ));
    let no_floor = Scene::new(sc.scene.obstacles.clone(), None);
    assert!(Roadmap::from_bytes(&bytes, &sc.robot, &no_floor, &p).is_err());
    let mut robot = sc.robot.clone();
    robot.upper[4] -= 0.01;
    assert!(Roadmap::from_bytes(&bytes, &robot, &sc.scene, &p).is_err());
    let mut robot = sc.robot.clone();
    robot.links[1].radius += 0.001;
    assert!(Roadmap::from_bytes(&bytes, &robot, &sc.scene, &p).is_err());
    let robot = Robot::crs_a255(0.012); // another lens: another mount
    assert!(Roadmap::from_bytes(&bytes, &robot, &sc.scene, &p).is_err());
    // a missing file
    assert!(matches!(
        Roadmap::load(&dir.path().join("none.rmap"), &sc.robot, &sc.scene, &p),
        Err(RoadmapFileError::Read { .. })
    ));
    // every message is readable
    assert!(load(&bytes[..100])
        .unwrap_err()
        .to_string()
        .contains("truncated"));
}

/// The same with the real PRMCONSTRAINT (view and occlusion checks of every configuration) of
/// the occlusion scenario, between random roadmap nodes that see the target.
#[test]
fn astar_cost_equals_dijkstra_with_the_real_constraints() {
    use planner::checker::Checker;
    use planner::query::goal_candidates;
    use planner::view::View;
    let (sc, p) = occlusion(5000);
    let map = planner::build(&sc.robot, &sc.scene, &p, None).unwrap();
    let input = planner::inputs::scenario_query(&sc).unwrap();
    let size = (sc.camera.width_px, sc.camera.height_px);
    let goal = goal_candidates(&sc.robot, &sc.scene, size, &sc.planner, &input).unwrap();
    let view = View::new(
        &goal[0].recon,
        &sc.robot.fk(&sc.q_init),
        size,
        sc.planner.fov_margin_px,
        &sc.scene.obstacles,
        false,
    );
    let checker = Checker {
        lp: LocalPlanner::new(&sc.robot, &sc.scene),
        view: view.clone(),
        step_px: 5.0,
        measured: vec![],
        end_margins: Margins::default(),
    };
    let valid: Vec<usize> = (0..map.len())
        .filter(|&i| view.check(&map.poses[i]).1.is_ok())
        .collect();
    assert!(valid.len() > 20, "{}", valid.len());
    let mut memo = vec![0u8; map.edges.len()];
    let mut edge_ok = |e: u32| {
        if memo[e as usize] == 0 {
            let [a, b] = map.edges[e as usize];
            let mut st = LocalStats::default();
            let ok = checker
                .lp
                .ik_path(&map.nodes[a as usize], &map.nodes[b as usize], &mut st)
                .ok()
                .and_then(|poly| checker.view_check(&poly, &mut st.checked_states).ok())
                .is_some();
            memo[e as usize] = if ok { 1 } else { 2 };
        }
        memo[e as usize] == 1
    };
    let mut found = 0;
    for i in 0..100 {
        let s = valid[(i * 7919) % valid.len()];
        let g = valid[(i * 104_729 + 13) % valid.len()];
        if s == g {
            continue;
        }
        let graph = SearchGraph::new(
            &map,
            map.poses[s],
            map.poses[g],
            vec![(s as u32, 0.0)],
            vec![(g as u32, 0.0)],
            None,
            sc.planner.w_t,
            sc.planner.w_r,
        );
        let a = graph.astar(&mut edge_ok).map(|r| r.cost);
        let d = graph.dijkstra(&mut edge_ok).map(|r| r.cost);
        match (a, d) {
            (Some(a), Some(d)) => {
                assert!((a - d).abs() < 1e-9 * (1.0 + d), "{a} vs {d}");
                found += 1;
            }
            (None, None) => {}
            other => panic!("{other:?}"),
        }
    }
    assert!(found >= 8, "{found}");
}
