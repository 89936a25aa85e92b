//! ONNX detector throughput: inferences per second (criterion's median) of
//! the tiny grid model (`kp_valid`, mostly runtime overhead) and of a small
//! real CNN (`kp_cnn`: four stride-2 3x3 convs, 3->16->32->64->64 channels at
//! 180x320), each at 1 and 2 intra-op threads, on a 320x180 frame (no
//! resize) and, for the grid model, on a 1280x720 frame (area resize
//! included). Also the preprocessing alone (1280x720 -> 320x180), and the
//! shipped model (`models/keypoints-rt.onnx`, flip ensemble in the graph:
//! four network passes per inference) on a 320x180 frame, the number the
//! keypoint issue's speed floor (>= 200 inferences/s) is about.
//!
//! `IBVSD_BENCH_ONNX=NAME=FILE[,NAME=FILE…]` adds models that are not in
//! the repository (the paper's VGG-19-avg export is 81 MB), so the speed
//! ratio of issue 14 (whole shipped graph ≥ 20× VGG-19-avg, 2 threads) is
//! measured in one command by the same runtime and detector code.
//!
//! Needs the onnxruntime wheel (scripts/setup); ORT_DYLIB_PATH overrides.

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use ibvsd::camera::Frame;
use ibvsd::detect::onnx::resample::Resampler;
use ibvsd::detect::onnx::{Layout, OnnxConfig, OnnxDetector, Preprocess};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn library() -> PathBuf {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) {
        return PathBuf::from(p);
    }
    let out = std::process::Command::new(root().join("scripts/find-ort"))
        .output()
        .expect("run scripts/find-ort");
    assert!(
        out.status.success(),
        "ONNX Runtime not installed: run scripts/setup"
    );
    PathBuf::from(String::from_utf8(out.stdout).expect("utf-8 path").trim())
}

fn frame(w: u32, h: u32) -> Frame {
    let mut f = Frame::new(w, h);
    for (i, b) in f.rgb.iter_mut().enumerate() {
        *b = (i.wrapping_mul(2_654_435_761) >> 13) as u8;
    }
    f
}

fn bench(c: &mut Criterion) {
    let lib = library();
    let small = frame(320, 180);
    let big = frame(1280, 720);
    let mut g = c.benchmark_group("onnx");
    g.throughput(Throughput::Elements(1));
    let mut models: Vec<(String, PathBuf)> = [
        ("kp_valid", "tests/data/models/kp_valid.onnx"),
        ("kp_cnn", "tests/data/models/kp_cnn.onnx"),
        ("keypoints-rt", "models/keypoints-rt.onnx"),
    ]
    .into_iter()
    .map(|(n, p)| (n.to_owned(), root().join(p)))
    .collect();
    for item in std::env::var("IBVSD_BENCH_ONNX")
        .unwrap_or_default()
        .split(',')
    {
        if let Some((n, p)) = item.split_once('=') {
            models.push((n.to_owned(), PathBuf::from(p)));
        }
    }
    for (model, path) in &models {
        for threads in [1, 2] {
            let mut det = OnnxDetector::load(&OnnxConfig {
                model: path.clone(),
                library: Some(lib.clone()),
                threads,
                use_cuda: false,
            })
            .expect("load model");
            g.bench_function(format!("{model}/320x180/threads={threads}"), |b| {
                b.iter(|| black_box(det.infer_raw(black_box(&small)).expect("infer")))
            });
            if model == "kp_valid" {
                g.bench_function(format!("{model}/1280x720/threads={threads}"), |b| {
                    b.iter(|| black_box(det.infer_raw(black_box(&big)).expect("infer")))
                });
            }
        }
    }
    let mut r = Resampler::new(320, 180, Layout::Nchw, &Preprocess::default());
    let mut out = vec![0.0f32; r.len()];
    g.bench_function("preprocess/1280x720->320x180", |b| {
        b.iter(|| r.run(black_box(&big.rgb), 1280, 720, black_box(&mut out)))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
