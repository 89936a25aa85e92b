//! Renderer frame time at the network's 320 × 180 and the camera's
//! 1280 × 720 (default-ish scene with a tag, label and one distractor),
//! on 1 and 2 threads (`_t1`, `_t2`). The `cpu_` variants report the
//! calling thread's CPU time, so with 2 threads they show only the calling
//! thread's share (the spawned thread's CPU is not counted).

use criterion::{Criterion, criterion_group, criterion_main};
use ibvs_sim::render::{
    Distortion, FrameOptions, Intrinsics, Ranges, Renderer, Scene, SceneParams, look_at_pose,
};

/// This thread's CPU time: on the shared two-core VM wall time mostly
/// measures the other tenants, so the `cpu_` benchmarks report CPU time.
fn thread_cpu() -> std::time::Duration {
    clock(libc::CLOCK_THREAD_CPUTIME_ID)
}

/// The whole process's CPU time (all render threads together).
fn process_cpu() -> std::time::Duration {
    clock(libc::CLOCK_PROCESS_CPUTIME_ID)
}

fn clock(id: libc::clockid_t) -> std::time::Duration {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; both clock ids exist on Linux.
    unsafe { libc::clock_gettime(id, &mut ts) };
    std::time::Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

fn bench(c: &mut Criterion) {
    let p = SceneParams::random(5, &Ranges::default());
    let scene = Scene::new(&p).expect("scene");
    let bag = p.bag().expect("bag").center;
    let pose = look_at_pose([bag[0], bag[1], 0.0], 0.22, 0.2, 3.1, 0.1);
    for (k, threads) in [
        (Intrinsics::zed_mini_320x180(), 1),
        (Intrinsics::zed_mini_320x180(), 2),
        (Intrinsics::zed_mini_720p(), 1),
        (Intrinsics::zed_mini_720p(), 2),
    ] {
        let mut r = Renderer::new(k, Distortion::default()).expect("renderer");
        r.set_threads(threads);
        let mut buf = vec![0u8; 3 * k.width as usize * k.height as usize];
        let mut i = 0u64;
        c.bench_function(
            &format!("render_{}x{}_t{threads}", k.width, k.height),
            |b| {
                b.iter(|| {
                    i += 1;
                    let opts = FrameOptions {
                        frame_index: i,
                        motion: None,
                    };
                    r.render(&scene, &pose, &opts, &mut buf).expect("render")
                })
            },
        );
        for (prefix, cpu) in [
            ("cpu_", thread_cpu as fn() -> std::time::Duration),
            ("proc_cpu_", process_cpu),
        ] {
            c.bench_function(
                &format!("{prefix}render_{}x{}_t{threads}", k.width, k.height),
                |b| {
                    b.iter_custom(|iters| {
                        let t0 = cpu();
                        for _ in 0..iters {
                            i += 1;
                            let opts = FrameOptions {
                                frame_index: i,
                                motion: None,
                            };
                            std::hint::black_box(
                                r.render(&scene, &pose, &opts, &mut buf).expect("render"),
                            );
                        }
                        cpu() - t0
                    })
                },
            );
        }
    }
    c.bench_function("scene_new", |b| b.iter(|| Scene::new(&p).expect("scene")));
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(3));
    targets = bench
}
criterion_main!(benches);
