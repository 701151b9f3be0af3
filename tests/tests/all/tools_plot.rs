//! `vservo plot` writes every figure as a non-empty PNG that decodes and an SVG, from a log of a
//! real closed-loop run.

use crate::support::tools::*;
use std::time::Duration;

#[test]
fn plot_writes_images_that_decode() {
    let (sc, r, recs) = closed_loop_records(6000);
    assert!(recs.len() > 1000);
    let dir = tmpdir("plot");
    let path = write_log(
        &dir,
        run_info(&sc, &r.to_json(), "lockstep"),
        &recs,
        &[],
        1000,
        Duration::from_millis(25),
    );
    let out = dir.join("plots");
    let listed = vservo_ok(&[
        "plot",
        path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    for name in [
        "tracking",
        "camera_path_3d",
        "planned_image_trajectories",
        "initial_desired_images",
    ] {
        let png = out.join(format!("{name}.png"));
        let svg = out.join(format!("{name}.svg"));
        assert!(listed.contains(png.to_str().unwrap()), "{listed}");
        let img = image::open(&png)
            .unwrap_or_else(|e| panic!("{}: {e}", png.display()))
            .to_rgb8();
        assert!(
            img.width() >= 800 && img.height() >= 600,
            "{name}: {}x{}",
            img.width(),
            img.height()
        );
        // not blank: a good share of the pixels is not white
        let inked = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
        assert!(
            inked * 50 > (img.width() * img.height()) as usize,
            "{name} is almost blank"
        );
        let s = std::fs::read_to_string(&svg).unwrap();
        assert!(
            s.starts_with("<svg") && s.trim_end().ends_with("</svg>"),
            "{name}.svg"
        );
        assert!(s.contains("<text"), "{name}.svg has no text");
        assert!(
            s.contains("<polyline") || s.contains("<path"),
            "{name}.svg has no lines"
        );
    }
    // a truncated log still plots (the pauses above made several chunks)
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let out2 = dir.join("plots-cut");
    let o = vservo(&[
        "plot",
        cut.to_str().unwrap(),
        "--out",
        out2.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(image::open(out2.join("tracking.png")).is_ok());
}
