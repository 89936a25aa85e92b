//! `ibvsd render` and `ibvsd detect` end to end through the real binary: a
//! rendered frame's corners are found where its ground truth says, and bad
//! images get an error line each while the good ones are still processed.

use std::path::Path;
use std::process::Command;

fn ibvsd() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ibvsd"))
}

fn json_lines(stdout: &[u8]) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON: {l}: {e}")))
        .collect()
}

fn render(dir: &Path, name: &str, joints: &str, seed: u64) -> serde_json::Value {
    let png = dir.join(format!("{name}.png"));
    let labels = dir.join(format!("{name}.json"));
    let out = ibvsd()
        .args([
            "render",
            "--joints",
            joints,
            "--seed",
            &seed.to_string(),
            "--out",
        ])
        .arg(&png)
        .arg("--labels")
        .arg(&labels)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "render failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(&std::fs::read_to_string(labels).unwrap()).unwrap()
}

#[test]
fn rendered_corners_are_detected_and_bad_images_reported() {
    let dir = std::env::temp_dir().join(format!("ibvsd-cli-detect-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let a = render(&dir, "a", "0,0,-0.4,1.6", 0);
    let b = render(&dir, "b", "0.05,0.02,-0.42,1.55", 3);
    assert_eq!(a["corner_order"], "TL,TR,BR,BL");

    // Bad inputs: empty file, truncated PNG, missing file, a 1x1 image.
    std::fs::write(dir.join("empty.png"), b"").unwrap();
    let full = std::fs::read(dir.join("a.png")).unwrap();
    std::fs::write(dir.join("truncated.png"), &full[..full.len() / 3]).unwrap();
    image::save_buffer(
        dir.join("tiny.png"),
        &[0, 0, 0],
        1,
        1,
        image::ColorType::Rgb8,
    )
    .unwrap();

    let names = [
        "a.png",
        "empty.png",
        "truncated.png",
        "missing.png",
        "tiny.png",
        "b.png",
    ];
    let out = ibvsd()
        .args(["detect", "--detector", "quad"])
        .args(names.iter().map(|n| dir.join(n)))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1), "some images were bad");
    let lines = json_lines(&out.stdout);
    assert_eq!(lines.len(), names.len(), "one line per image, in order");
    for (line, name) in lines.iter().zip(names) {
        assert!(line["image"].as_str().unwrap().ends_with(name));
    }
    for (i, truth) in [(0, &a), (5, &b)] {
        assert_eq!(lines[i]["ok"], true, "{}", lines[i]);
        let found = lines[i]["corners"].as_array().unwrap();
        let gt = truth["corners"].as_array().unwrap();
        for (f, g) in found.iter().zip(gt) {
            let du = f[0].as_f64().unwrap() - g[0].as_f64().unwrap();
            let dv = f[1].as_f64().unwrap() - g[1].as_f64().unwrap();
            assert!(du.hypot(dv) < 1.0, "corner off by {du},{dv}: {}", lines[i]);
        }
    }
    for i in 1..=3 {
        assert_eq!(lines[i]["ok"], false);
        let err = lines[i]["error"].as_str().unwrap();
        assert!(err.contains(names[i]), "error names the file: {err}");
    }
    assert_eq!(lines[4]["ok"], false, "nothing to find in a 1x1 image");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn render_rejects_bad_joints() {
    let out = ibvsd()
        .args(["render", "--joints", "0,0,-0.4", "--out", "/tmp/never.png"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("expected 4"));
    let out = ibvsd()
        .args(["render", "--joints", "0,2.5,0,0", "--out", "/tmp/never.png"])
        .output()
        .unwrap();
    assert!(!out.status.success(), "joint 2 beyond its limit");
}
