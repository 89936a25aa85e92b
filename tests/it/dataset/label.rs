//! `ibvsd dataset label`: the Canny auto-labeller against the renderer's
//! ground truth on simulated images (both methods), and its files.

use crate::common::dataset::{dataset, ibvsd, tmp};
use ibvsd::dataset::format;
use ibvsd::dataset::label::{FAILURES_TXT, LabelOptions, label};
use ibvsd::detect::quad::QuadMethod;

#[test]
fn auto_labeller_error_against_ground_truth() {
    let d = dataset("label-50", 50, 5, 11);
    // The paper's method, on all 50.
    let r = label(&d, &LabelOptions::default(), &|_| {}).unwrap();
    let e = r.error.clone().expect("ground truth present");
    eprintln!("extreme_lines on {} sim images:\n{}", r.labelled, e.table());
    for (c, s) in &r.by_condition {
        eprintln!(
            "  {c:<14} n {:>3} median {:.2} px mean {:.2} px",
            s.n, s.median_px, s.mean_px
        );
    }
    assert_eq!(r.images, 50);
    assert_eq!(r.labelled + r.failures.len(), 50);
    let auto = format::read_labels(&d.join("labels_auto.csv")).unwrap();
    assert_eq!(auto.len(), r.labelled);
    let fails = std::fs::read_to_string(d.join(FAILURES_TXT)).unwrap();
    assert_eq!(fails.lines().count(), r.failures.len());
    // It assumes the bag's edges are the only ones in view: good on clean
    // scenes, poor with clutter. Bounds it achieves with margin.
    let clean = r
        .by_condition
        .get("clean")
        .or(r.by_condition.get("mixed"))
        .expect("clean or mixed frames");
    assert!(
        clean.median_px < 8.0,
        "extreme_lines median on clean frames {:.2} px",
        clean.median_px
    );
    assert!(
        e.median_px < 60.0,
        "extreme_lines median {:.2} px",
        e.median_px
    );

    // Ours, on the first 16 (slow in debug builds).
    let opts = LabelOptions {
        method: QuadMethod::Robust,
        out: Some(d.join("robust/labels.csv")),
        limit: 16,
        ..LabelOptions::default()
    };
    let r = label(&d, &opts, &|_| {}).unwrap();
    let e = r.error.clone().expect("ground truth present");
    eprintln!("robust on {} of 16 sim images:\n{}", r.labelled, e.table());
    assert!(
        r.labelled >= 12,
        "robust labelled only {} of 16",
        r.labelled
    );
    assert!(e.median_px < 0.5, "robust median {:.3} px", e.median_px);
    assert!(e.within_1px > 0.7, "robust within 1 px {:.2}", e.within_1px);
    assert!(d.join("robust").join(FAILURES_TXT).exists());
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn unlabelled_folder_json_and_errors() {
    let d = dataset("label-json", 3, 3, 2);
    // Without labels.csv: every images/*.png, no error report.
    std::fs::remove_file(d.join("labels.csv")).unwrap();
    let out = ibvsd(&["dataset", "label", d.to_str().unwrap(), "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["images"], 3);
    assert!(v["error"].is_null());
    // Refuses to overwrite ground truth.
    let g = dataset("label-gt", 1, 1, 3);
    let out = ibvsd(&[
        "dataset",
        "label",
        g.to_str().unwrap(),
        "--out",
        g.join("labels.csv").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("ground truth"));
    // Malformed labels.csv: file:line.
    let bad = tmp("label-bad");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::write(
        bad.join("labels.csv"),
        "file,x1,y1,x2,y2,x3,y3,x4,y4\nimages/00000.png,0.1,0.2,0.3,0.4,0.5,0.6,0.7\n",
    )
    .unwrap();
    let out = ibvsd(&["dataset", "label", bad.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        err.contains("labels.csv:2:") && err.contains("9 fields"),
        "{err}"
    );
    // A missing image is a failure row, not a crash.
    std::fs::write(
        bad.join("labels.csv"),
        "file,x1,y1,x2,y2,x3,y3,x4,y4\nimages/00000.png,0.1,0.2,0.3,0.2,0.3,0.4,0.1,0.4\n",
    )
    .unwrap();
    let out = ibvsd(&["dataset", "label", bad.to_str().unwrap(), "--quiet"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let fails = std::fs::read_to_string(bad.join(FAILURES_TXT)).unwrap();
    assert!(
        fails.starts_with("images/00000.png\t") && fails.contains("does not exist"),
        "{fails}"
    );
    for x in [d, g, bad] {
        let _ = std::fs::remove_dir_all(x);
    }
}
