use super::*;
use iceoryx2::prelude::ZeroCopySend;
use std::time::Duration;

fn type_name<T: ZeroCopySend>() -> &'static str {
    // SAFETY: only reads the static name.
    unsafe { <T as ZeroCopySend>::type_name() }
}

#[test]
fn type_names_carry_the_schema_version() {
    let suffix = format!("/v{SCHEMA_VERSION}");
    for name in [
        type_name::<Header>(),
        type_name::<JointState>(),
        type_name::<Feature>(),
        type_name::<CameraFeatures>(),
        type_name::<JointCommand>(),
        type_name::<PlantCounters>(),
        type_name::<PlantStatus>(),
        type_name::<ControllerStatus>(),
        type_name::<ReferenceHeader>(),
        type_name::<ReferenceSegment>(),
        type_name::<ControlRequest>(),
        type_name::<ControlResponse>(),
        type_name::<FaultInjection>(),
        type_name::<PlantControlRequest>(),
        type_name::<PlantControlResponse>(),
    ] {
        assert!(name.starts_with("vservo/"), "{name}");
        assert!(name.ends_with(&suffix), "{name} must end in {suffix}");
    }
}

#[test]
fn layouts_have_no_hidden_padding() {
    use std::mem::size_of;
    assert_eq!(size_of::<Header>(), 40);
    assert_eq!(size_of::<JointState>(), 40 + 80 + 8);
    assert_eq!(size_of::<Feature>(), 24);
    assert_eq!(size_of::<CameraFeatures>(), 40 + 24 + 24 * MAX_FEATURES);
    assert_eq!(size_of::<JointCommand>(), 40 + 8 + 80);
    assert_eq!(
        size_of::<ReferenceSegment>(),
        16 + 32 * (MAX_S_CHANNELS + MAX_FEATURES + 5)
    );
}

#[test]
fn enums_round_trip_and_unknowns_are_caught() {
    for s in [
        FeatureState::Visible,
        FeatureState::Outside,
        FeatureState::Occluded,
        FeatureState::Behind,
    ] {
        assert_eq!(FeatureState::from_u32(s.as_u32()), s);
    }
    assert_eq!(FeatureState::from_u32(0), FeatureState::Invalid);
    assert_eq!(CommandMode::from_u32(0), CommandMode::Invalid);
    assert_eq!(CommandMode::from_u32(77), CommandMode::Invalid);
    assert_eq!(FaultCode::from_u32(0), FaultCode::None);
    assert_eq!(FaultCode::from_u32(1234), FaultCode::Unknown);
    // a zeroed feature is not usable
    assert!(!Feature::default().is_usable());
}

#[test]
fn prefix_rules() {
    assert!(Prefix::new("vservo").is_ok());
    assert!(Prefix::new("lab/cell-1.a_b").is_ok());
    for bad in ["", "/x", "x/", "a//b", "sp ace", "ü", &"x".repeat(97)] {
        assert!(Prefix::new(bad).is_err(), "{bad:?}");
    }
    assert_eq!(
        Prefix::resolve(Some("abc"))
            .unwrap()
            .service(service::COMMAND),
        "abc/daemon/command"
    );
    let a = Prefix::unique("t");
    let b = Prefix::unique("t");
    assert_ne!(a, b);
    assert!(Prefix::new(a.as_str()).is_ok());
}

fn sample_reference(n_seg: usize) -> OwnedReference {
    let mut h = ReferenceHeader {
        n_features: 4,
        intrinsics_px: [1240.0, 1240.0, 694.0, 519.0],
        d_star_m: 0.5,
        ..ReferenceHeader::default()
    };
    h.set_scenario_name("unit-test");
    for j in 0..8 {
        h.s_desired_px[j] = 100.0 + j as f64;
    }
    let segs = (0..n_seg)
        .map(|i| {
            let mut s = ReferenceSegment {
                t0_s: i as f64 * 0.01,
                t1_s: (i + 1) as f64 * 0.01,
                ..ReferenceSegment::default()
            };
            for c in 0..8 {
                // u = 10 t + c: C = 10, D = value at t0
                s.s[c] = [0.0, 0.0, 10.0, 10.0 * s.t0_s + c as f64];
            }
            s.rho[0] = [0.0, 0.0, 0.0, 1.0];
            s
        })
        .collect();
    OwnedReference::new(h, segs).unwrap()
}

#[test]
fn reference_validation_catches_tampering_timing_and_counts() {
    let r = sample_reference(100);
    assert_eq!(r.header.n_segments, 100);
    assert!((r.duration_s() - 1.0).abs() < 1e-12);
    assert_eq!(r.header.scenario_name(), "unit-test");
    // a copy from the wire validates, including the id
    let w = OwnedReference::from_wire(&r.header, &r.segments).unwrap();
    assert_eq!(w, r);
    // tampering is caught
    let mut segs = r.segments.clone();
    segs[10].s[0][3] += 1.0;
    assert!(matches!(
        OwnedReference::from_wire(&r.header, &segs),
        Err(ReferenceError::IdMismatch { .. })
    ));
    segs[10].s[0][3] = f64::NAN;
    assert!(matches!(
        OwnedReference::from_wire(&r.header, &segs),
        Err(ReferenceError::NotFinite(_))
    ));
    let mut segs = r.segments.clone();
    segs[5].t0_s += 0.001;
    assert!(matches!(
        OwnedReference::new(r.header, segs),
        Err(ReferenceError::Timing(5))
    ));
    assert!(matches!(
        OwnedReference::from_wire(&r.header, &r.segments[..50]),
        Err(ReferenceError::SegmentCount { .. })
    ));
    // regulation only: no segments, desired image everywhere
    let h = ReferenceHeader {
        flags: reference_flags::REGULATION_ONLY,
        ..r.header
    };
    let reg = OwnedReference::new(h, vec![]).unwrap();
    assert!(reg.is_regulation_only());
    assert_eq!(reg.header.s_desired_px[2], 102.0);
    let h = ReferenceHeader { flags: 0, ..h };
    assert_eq!(OwnedReference::new(h, vec![]), Err(ReferenceError::Empty));
}

#[test]
fn text_fields_truncate_on_char_boundaries() {
    let mut b = [0u8; 4];
    msg::write_text(&mut b, "aßc");
    assert_eq!(msg::read_text(&b), "aßc");
    msg::write_text(&mut b, "abcß");
    assert_eq!(msg::read_text(&b), "abc");
}

#[test]
fn pubsub_round_trip_and_late_subscriber_gets_history() {
    Ipc::init_logging();
    let p = Prefix::unique("ipc-pubsub");
    let a = Ipc::builder(&p, "writer").create().unwrap();
    let b = Ipc::builder(&p, "reader").create().unwrap();
    let publisher = a.publisher::<JointState>().unwrap();
    let mut js = JointState {
        header: Header::new(7, 7, 7_000_000),
        ..JointState::default()
    };
    js.q[2] = 0.25;
    publisher.send_copy(js).unwrap();
    // subscribed after the send: history delivers it (on the publisher's next connection
    // update, which every send also does)
    let sub = b.subscriber::<JointState>().unwrap();
    use iceoryx2::port::update_connections::UpdateConnections;
    publisher.update_connections().unwrap();
    let got = sub.receive().unwrap().expect("history sample");
    assert_eq!(*got.payload(), js);
    assert!(got.header.is_current());
    // another prefix sees nothing
    let c = Ipc::builder(&Prefix::unique("ipc-other"), "reader")
        .create()
        .unwrap();
    let sub_c = c.subscriber::<JointState>().unwrap();
    assert!(sub_c.receive().unwrap().is_none());
}

#[test]
fn schema_mismatch_is_a_clear_error() {
    use iceoryx2::prelude::*;
    use iceoryx2::service::attribute::{AttributeKey, AttributeValue, AttributeVerifier};
    Ipc::init_logging();
    let p = Prefix::unique("ipc-schema");
    // a "future" build creates the service with schema v999
    let node = NodeBuilder::new()
        .config(&conn::config())
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap();
    let name = ServiceName::new(&p.service(service::JOINT_STATE)).unwrap();
    let v = AttributeVerifier::new()
        .require(
            &AttributeKey::try_from(SCHEMA_ATTRIBUTE).unwrap(),
            &AttributeValue::try_from("999").unwrap(),
        )
        .unwrap();
    let _svc = node
        .service_builder(&name)
        .publish_subscribe::<JointState>()
        .history_size(conn::qos::HISTORY)
        .subscriber_max_buffer_size(conn::qos::SUBSCRIBER_BUFFER)
        .max_publishers(conn::qos::MAX_PUBLISHERS)
        .max_subscribers(conn::qos::MAX_SUBSCRIBERS)
        .max_nodes(conn::qos::MAX_NODES)
        .open_or_create_with_attributes(&v)
        .unwrap();
    let ours = Ipc::builder(&p, "reader").create().unwrap();
    let err = ours.subscriber::<JointState>().unwrap_err();
    match &err {
        IpcError::SchemaMismatch { theirs, ours, .. } => {
            assert_eq!(theirs, "v999");
            assert_eq!(*ours, SCHEMA_VERSION);
        }
        e => panic!("expected SchemaMismatch, got {e}"),
    }
    let text = err.to_string();
    assert!(
        text.contains("schema version mismatch") && text.contains("v999"),
        "{text}"
    );

    // same version, different layout (an old build of JointState under the same name)
    #[repr(C)]
    #[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
    #[type_name("vservo/JointState/v2")]
    struct OldJointState {
        q: [f64; 5],
    }
    let p2 = Prefix::unique("ipc-layout");
    let name2 = ServiceName::new(&p2.service(service::JOINT_STATE)).unwrap();
    let v_ok = AttributeVerifier::new()
        .require(
            &AttributeKey::try_from(SCHEMA_ATTRIBUTE).unwrap(),
            &AttributeValue::try_from(SCHEMA_VERSION.to_string().as_str()).unwrap(),
        )
        .unwrap();
    let _old = node
        .service_builder(&name2)
        .publish_subscribe::<OldJointState>()
        .open_or_create_with_attributes(&v_ok)
        .unwrap();
    let ours2 = Ipc::builder(&p2, "reader").create().unwrap();
    let err = ours2.subscriber::<JointState>().unwrap_err();
    assert!(matches!(err, IpcError::SchemaMismatch { .. }), "{err}");

    // a foreign client's plain open_or_create(): no attribute at all
    let p3 = Prefix::unique("ipc-foreign");
    let name3 = ServiceName::new(&p3.service(service::JOINT_STATE)).unwrap();
    let _foreign = node
        .service_builder(&name3)
        .publish_subscribe::<JointState>()
        .open_or_create()
        .unwrap();
    let ours3 = Ipc::builder(&p3, "reader").create().unwrap();
    let err = ours3.subscriber::<JointState>().unwrap_err();
    assert!(matches!(err, IpcError::ForeignService { .. }), "{err}");
    let text = err.to_string();
    assert!(
        text.contains("created without the attribute vservo.schema_version")
            && text.contains("foreign client"),
        "{text}"
    );
}

#[test]
fn control_service_round_trip_with_a_large_reference() {
    Ipc::init_logging();
    let p = Prefix::unique("ipc-control");
    let daemon = Ipc::builder(&p, "daemon").create().unwrap();
    let server = daemon.server::<crate::DaemonControl>().unwrap();
    // more segments than preallocated: the client's slice must grow
    let r = sample_reference(3 * conn::qos::INITIAL_SEGMENTS + 5);
    let (tx, rx) = std::sync::mpsc::channel::<Option<OwnedReference>>();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stop2 = stop.clone();
    // the server runs in this thread (ports are single-threaded), the client in another
    let p2 = p.clone();
    let client_thread = std::thread::spawn(move || {
        let tool = Ipc::builder(&p2, "tool").create().unwrap();
        let mut client = tool.client::<crate::DaemonControl>().unwrap();
        let ack = client
            .load_reference(&r, Duration::from_secs(5))
            .expect("load");
        let st = client.status(Duration::from_secs(5)).expect("status");
        stop2.store(true, std::sync::atomic::Ordering::Relaxed);
        (r, ack, st)
    });
    let mut owned = None;
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        server
            .poll(ControllerStatus::default(), |req, segs| match req.kind() {
                ControlKind::LoadReference => {
                    match OwnedReference::from_wire(&req.reference, segs) {
                        Ok(o) => {
                            let id = o.header.reference_id;
                            owned = Some(o);
                            let st = ControllerStatus {
                                reference_id: id,
                                state: ControllerState::Ready.as_u32(),
                                ..ControllerStatus::default()
                            };
                            ControlResponse::ok(req.request_id, st, "loaded")
                        }
                        Err(e) => ControlResponse::error(
                            req.request_id,
                            ControlError::InvalidReference,
                            ControllerStatus::default(),
                            &e.to_string(),
                        ),
                    }
                }
                _ => ControlResponse::ok(req.request_id, ControllerStatus::default(), "status"),
            })
            .unwrap();
        std::thread::sleep(Duration::from_micros(100));
    }
    let (r, ack, st) = client_thread.join().unwrap();
    tx.send(owned.clone()).unwrap();
    drop(rx);
    assert!(ack.is_ok(), "{}", ack.message());
    assert_eq!(ack.message(), "loaded");
    assert_eq!(ack.status.reference_id, r.header.reference_id);
    assert_eq!(ack.status.state(), ControllerState::Ready);
    assert!(st.is_ok());
    // the daemon owns an identical copy
    assert_eq!(owned.unwrap(), r);
}

#[test]
fn control_client_without_server_errors() {
    Ipc::init_logging();
    let p = Prefix::unique("ipc-noserver");
    let tool = Ipc::builder(&p, "tool").create().unwrap();
    let mut client = tool.client::<crate::DaemonControl>().unwrap();
    let e = client.status(Duration::from_millis(100)).unwrap_err();
    assert!(matches!(e, IpcError::NoServer(_)), "{e}");
}

/// A plant stand-in: publishes tick `k` as the plant does (status, features, joint state, event).
struct FakePlant {
    status: conn::Pub<PlantStatus>,
    feat: conn::Pub<CameraFeatures>,
    js: conn::Pub<JointState>,
    tick: iceoryx2::port::notifier::Notifier<conn::Svc>,
}

impl FakePlant {
    fn new(ipc: &Ipc) -> FakePlant {
        FakePlant {
            status: ipc.publisher().unwrap(),
            feat: ipc.publisher().unwrap(),
            js: ipc.publisher().unwrap(),
            tick: ipc.notifier(service::PLANT_TICK).unwrap(),
        }
    }
    /// Publishes tick `k`; `features: false` leaves them out as a subscriber that joined
    /// mid-tick would see it.
    fn publish(&self, k: u64, features: bool) {
        let h = Header::new(k, k, k * TICK_NS);
        self.status
            .send_copy(PlantStatus {
                header: h,
                ..PlantStatus::default()
            })
            .unwrap();
        if features {
            self.feat
                .send_copy(CameraFeatures {
                    header: h,
                    ..CameraFeatures::default()
                })
                .unwrap();
        }
        self.js
            .send_copy(JointState {
                header: h,
                ..JointState::default()
            })
            .unwrap();
        self.tick.notify().unwrap();
    }
}

#[test]
fn the_commander_skips_answered_and_incomplete_ticks_and_sees_a_restart() {
    use crate::lockstep::Commander;
    Ipc::init_logging();
    let p = Prefix::unique("ipc-commander");
    let plant_node = Ipc::builder(&p, "plant").create().unwrap();
    let plant = FakePlant::new(&plant_node);
    let mut c = Commander::connect(&p, "commander").unwrap();
    let wait = Duration::from_millis(200);
    let answer = |c: &mut Commander, k: u64| {
        let m = JointCommand {
            header: Header::new(0, k, k * TICK_NS),
            ..JointCommand::default()
        };
        c.send(m, true).unwrap();
    };
    // an incomplete tick is not returned; its repeat is
    plant.publish(0, false);
    assert_eq!(c.wait_tick(Duration::from_millis(20)).unwrap(), None);
    assert_eq!(c.skipped().incomplete, 1);
    plant.publish(0, true);
    let t = c.wait_tick(wait).unwrap().expect("tick 0");
    assert_eq!(t.state.header.tick, 0);
    assert!(t.features.is_some());
    // a tick returned but not answered comes back with its repeat (an idle daemon)
    plant.publish(0, true);
    assert_eq!(c.wait_tick(wait).unwrap().unwrap().state.header.tick, 0);
    answer(&mut c, 0);
    assert_eq!(c.last_answered(), Some(0));
    // the repeat of an answered tick is skipped and counted
    plant.publish(0, true);
    plant.publish(1, true);
    assert_eq!(c.wait_tick(wait).unwrap().unwrap().state.header.tick, 1);
    assert_eq!(c.skipped().duplicates, 1);
    answer(&mut c, 1);
    plant.publish(2, true);
    assert_eq!(c.wait_tick(wait).unwrap().unwrap().state.header.tick, 2);
    answer(&mut c, 2);
    // tick 0 after tick 2: the plant restarted
    plant.publish(0, true);
    assert_eq!(c.wait_tick(wait).unwrap().unwrap().state.header.tick, 0);
    assert_eq!(c.skipped().restarts, 1);
    assert_eq!(c.last_answered(), None);
    // the commander numbers its commands
    assert_eq!(c.next_seq(), 3);
}

#[test]
fn a_second_exclusive_node_of_a_role_is_refused_naming_the_first() {
    Ipc::init_logging();
    let p = Prefix::unique("ipc-excl");
    let first = Ipc::builder(&p, "owner").exclusive().create().unwrap();
    let e = Ipc::builder(&p, "owner").exclusive().create().unwrap_err();
    let msg = e.to_string();
    match e {
        IpcError::Busy { pid, node, .. } => {
            assert_eq!(pid, std::process::id() as i32);
            assert_eq!(node, format!("owner@{p}"));
        }
        other => panic!("expected Busy, got {other:?}"),
    }
    assert!(
        msg.contains(&format!("pid {}", std::process::id())) && msg.contains("owner@"),
        "{msg}"
    );
    let o = live_owner(&p, "owner")
        .unwrap()
        .expect("the first is alive");
    assert_eq!(o.pid, std::process::id() as i32);
    assert!(live_owner(&p, "nobody").unwrap().is_none());
    // another role, a non-exclusive node of the same role and another prefix are not refused
    let _other_role = Ipc::builder(&p, "tool").exclusive().create().unwrap();
    let _shared = Ipc::builder(&p, "owner").create().unwrap();
    let _elsewhere = Ipc::builder(&Prefix::unique("ipc-excl2"), "owner")
        .exclusive()
        .create()
        .unwrap();
    // once the owner is gone the role is free again
    drop(first);
    drop(_shared);
    Ipc::builder(&p, "owner").exclusive().create().unwrap();
}

/// A fresh temporary directory, `<tmp>/<tag>-<random suffix>`, removed when dropped.
fn tmpdir(tag: &str) -> tempfile::TempDir {
    let d = tempfile::Builder::new()
        .prefix(&format!("{tag}-"))
        .tempdir()
        .expect("temp dir");
    d
}

#[test]
fn a_file_lock_is_refused_while_held_and_free_once_dropped() {
    let dir = tmpdir("vservo-lock");
    let path = dir.path().join("x.lock");
    let held = supervise::FileLock::try_take(&path).unwrap().expect("free");
    held.write_note("pid 42").unwrap();
    held.write_note("pid 7").unwrap();
    assert_eq!(supervise::read_note(&path), "pid 7");
    // a second open file description is refused, even in the same process
    assert!(supervise::FileLock::try_take(&path).unwrap().is_none());
    drop(held);
    assert!(supervise::FileLock::try_take(&path).unwrap().is_some());
}

#[test]
fn a_held_lock_is_waited_for_at_most_the_timeout_and_taken_once_free() {
    let dir = tmpdir("vservo-lockwait");
    let path = dir.path().join("x.lock");
    let held = supervise::FileLock::try_take(&path).unwrap().expect("free");
    // a stuck holder: the wait gives up (it blocked forever before)
    let t = std::time::Duration::from_millis(50);
    assert!(supervise::FileLock::wait_at_most(&path, t)
        .unwrap()
        .is_none());
    // a holder that lets go: the waiter gets it
    let releaser = std::thread::spawn(move || {
        std::thread::sleep(std::time::Duration::from_millis(20));
        drop(held);
    });
    let got = supervise::FileLock::wait_at_most(&path, std::time::Duration::from_secs(60));
    assert!(got.unwrap().is_some());
    releaser.join().unwrap();
}

#[test]
fn of_eight_exclusive_nodes_started_at_once_exactly_one_is_created() {
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::{Arc, Barrier};
    Ipc::init_logging();
    let p = Prefix::unique("ipc-race");
    let n = 8;
    let (go, tried) = (Arc::new(Barrier::new(n)), Arc::new(Barrier::new(n)));
    let (made, busy) = (Arc::new(AtomicUsize::new(0)), Arc::new(AtomicUsize::new(0)));
    let threads: Vec<_> = (0..n)
        .map(|_| {
            let (p, go, tried) = (p.clone(), go.clone(), tried.clone());
            let (made, busy) = (made.clone(), busy.clone());
            std::thread::spawn(move || {
                go.wait();
                let r = Ipc::builder(&p, "owner").exclusive().create();
                match &r {
                    Ok(_) => made.fetch_add(1, Ordering::SeqCst),
                    Err(IpcError::Busy { .. }) => busy.fetch_add(1, Ordering::SeqCst),
                    Err(e) => panic!("{e}"),
                };
                // every node lives until all have tried
                tried.wait();
                drop(r);
            })
        })
        .collect();
    for t in threads {
        t.join().unwrap();
    }
    assert_eq!(made.load(Ordering::SeqCst), 1);
    assert_eq!(busy.load(Ordering::SeqCst), n - 1);
}

#[test]
fn unfinished_service_files_of_a_dead_creator_are_removed_and_nothing_else() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tmpdir("vservo-shm");
    let old = std::time::SystemTime::now() - Duration::from_secs(10);
    let make = |name: &str, mode: u32, bytes: &[u8], modified: std::time::SystemTime| {
        let p = dir.path().join(name);
        std::fs::write(&p, bytes).unwrap();
        let f = std::fs::File::options().write(true).open(&p).unwrap();
        f.set_modified(modified).unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode)).unwrap();
        p
    };
    // what a process killed between shm_open and the set-up leaves: empty, write-only
    let dead = make("iox2_abc_1.dynamic", 0o200, b"", old);
    let ready = make("iox2_abc_2.dynamic", 0o600, b"", old);
    let full = make("iox2_abc_3.dynamic", 0o200, b"data", old);
    let data = make("iox2_abc_4.data", 0o200, b"", old);
    let other = make("other_5.dynamic", 0o200, b"", old);
    let dynamic = conn::Unfinished::DynamicConfig;
    let removed =
        conn::remove_unfinished_in(dir.path(), dynamic, "iox2_", Duration::from_millis(100));
    assert_eq!(removed, 1);
    assert!(!dead.exists());
    for kept in [&ready, &full, &data, &other] {
        assert!(kept.exists(), "{}", kept.display());
    }
    // a young one is waited for (the time-out), then removed if still unfinished
    let young = make(
        "iox2_abc_6.dynamic",
        0o200,
        b"",
        std::time::SystemTime::now(),
    );
    assert_eq!(
        conn::remove_unfinished_in(dir.path(), dynamic, "iox2_", Duration::from_millis(100)),
        1
    );
    assert!(!young.exists());
    // a static config left in its creation mode (0600), not a finished one (0400)
    let hung = make("iox2_def.service", 0o600, b"{}", old);
    let done = make("iox2_fed.service", 0o400, b"{}", old);
    let stat = conn::Unfinished::StaticConfig;
    assert_eq!(
        conn::remove_unfinished_in(dir.path(), stat, "iox2_", Duration::from_millis(100)),
        1
    );
    assert!(!hung.exists() && done.exists());
}

/// The reference id's test vector, as `ipc-schema/README.md` documents it for foreign clients.
#[test]
fn the_reference_id_test_vector_of_the_readme() {
    use crate::{OwnedReference, ReferenceHeader, ReferenceSegment};
    let mut h = ReferenceHeader {
        n_features: 1,
        intrinsics_px: [800.0, 800.0, 320.0, 240.0],
        d_star_m: 0.5,
        ..ReferenceHeader::default()
    };
    h.s_initial_px[..2].copy_from_slice(&[300.0, 200.0]);
    h.s_desired_px[..2].copy_from_slice(&[320.0, 240.0]);
    h.rho_desired[0] = 1.0;
    h.set_scenario_name("vector");
    let mut seg = ReferenceSegment {
        t0_s: 0.0,
        t1_s: 2.0,
        ..ReferenceSegment::default()
    };
    // u(t) = 300 + 10 t, v(t) = 200 + 20 t, rho = 1: [A, B, C, D]
    seg.s[0] = [0.0, 0.0, 10.0, 300.0];
    seg.s[1] = [0.0, 0.0, 20.0, 200.0];
    seg.rho[0] = [0.0, 0.0, 0.0, 1.0];
    let r = OwnedReference::new(h, vec![seg]).unwrap();
    assert_eq!(r.header.n_segments, 1);
    assert_eq!(r.header.duration_s, 2.0);
    assert_eq!(r.header.reference_id, REFERENCE_ID_TEST_VECTOR);
}

/// Computed independently by a 30-line Python FNV-1a over the README's byte list.
const REFERENCE_ID_TEST_VECTOR: u64 = 0xf0d9_63bb_091e_adc7;
