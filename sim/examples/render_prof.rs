//! Profiling driver: renders the `benches/render.rs` scene and pose a few
//! times on one thread, for `valgrind --tool=callgrind` instruction counts
//! (load-independent, unlike wall time on a shared machine):
//!
//! ```text
//! cargo build --release -p ibvs-sim --example render_prof
//! valgrind --tool=callgrind --toggle-collect='*Renderer::render*' \
//!     target/release/examples/render_prof 720p 5
//! ```
//!
//! Arguments: `720p` or `320` (default 720p), frames (default 5).

use ibvs_sim::render::{
    Distortion, FrameOptions, Intrinsics, Ranges, Renderer, Scene, SceneParams, look_at_pose,
};

fn main() {
    let mut args = std::env::args().skip(1);
    let k = match args.next().as_deref() {
        Some("320") => Intrinsics::zed_mini_320x180(),
        _ => Intrinsics::zed_mini_720p(),
    };
    let frames: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(5);
    let p = SceneParams::random(5, &Ranges::default());
    let scene = Scene::new(&p).expect("scene");
    let bag = p.bag().expect("bag").center;
    let pose = look_at_pose([bag[0], bag[1], 0.0], 0.22, 0.2, 3.1, 0.1);
    let mut r = Renderer::new(k, Distortion::default()).expect("renderer");
    let mut buf = vec![0u8; 3 * k.width as usize * k.height as usize];
    for i in 1..=frames {
        let opts = FrameOptions {
            frame_index: i,
            motion: None,
        };
        r.render(&scene, &pose, &opts, &mut buf).expect("render");
    }
    // FNV-1a of the last frame.
    let h = buf.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    });
    println!("{h:016x}");
}
