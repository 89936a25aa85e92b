//! Renderer frame time at the network's 320 × 180 and the camera's
//! 1280 × 720 (default-ish scene with a tag, label and one distractor).

use criterion::{Criterion, criterion_group, criterion_main};
use ibvs_sim::render::{
    Distortion, FrameOptions, Intrinsics, Ranges, Renderer, Scene, SceneParams, look_at_pose,
};

fn bench(c: &mut Criterion) {
    let p = SceneParams::random(5, &Ranges::default());
    let scene = Scene::new(&p).expect("scene");
    let bag = p.bag().expect("bag").center;
    let pose = look_at_pose([bag[0], bag[1], 0.0], 0.22, 0.2, 3.1, 0.1);
    for k in [Intrinsics::zed_mini_320x180(), Intrinsics::zed_mini_720p()] {
        let mut r = Renderer::new(k, Distortion::default()).expect("renderer");
        let mut buf = vec![0u8; 3 * k.width as usize * k.height as usize];
        let mut i = 0u64;
        c.bench_function(&format!("render_{}x{}", k.width, k.height), |b| {
            b.iter(|| {
                i += 1;
                let opts = FrameOptions {
                    frame_index: i,
                    motion: None,
                };
                r.render(&scene, &pose, &opts, &mut buf).expect("render")
            })
        });
    }
    c.bench_function("scene_new", |b| b.iter(|| Scene::new(&p).expect("scene")));
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(3));
    targets = bench
}
criterion_main!(benches);
