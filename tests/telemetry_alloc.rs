//! Heap use of telemetry publishing, which runs in the 200 Hz control
//! thread. A counting global allocator (counting only on the thread under
//! test) shows: `BackgroundPublisher` and the CSV writer never allocate per
//! sample; the direct iceoryx2 `Publisher` makes exactly iceoryx2 0.10's one
//! small allocation per loan, no more.

#[path = "common/alloc.rs"]
mod counting;

use ibvsd::telemetry::csv::CsvWriter;
use ibvsd::telemetry::{BackgroundPublisher, Publisher, State, StateSink, Subscriber};

/// Allocations made by `f` on this thread.
fn allocations(f: impl FnOnce()) -> usize {
    counting::allocations_here(f).0
}

fn sample(k: u64) -> State {
    State {
        version: State::VERSION,
        sequence: k,
        q: [k as f64 * 1e-3, -0.5, 1.0 / 3.0, 2.0],
        error_norm: 1.0 / (1.0 + k as f64),
        ..State::default()
    }
}

fn service(name: &str) -> String {
    format!("ibvsd-test/{}/{name}", std::process::id())
}

#[test]
fn direct_publisher_allocates_only_iceoryx2s_sample_handle() {
    let s = service("alloc-direct");
    let mut p = Publisher::open(&s, 100, 16).unwrap();
    let mut sub = Subscriber::open(&s).unwrap();
    // Warm-up: the first send connects to the subscriber.
    for k in 0..10 {
        p.publish(&sample(k)).unwrap();
    }
    let mut n = 0;
    for k in 10..1010 {
        n += allocations(|| p.publish(&sample(k)).unwrap());
        // Read only every 50th cycle, so the buffer also overflows.
        if k % 50 == 0 {
            while sub.receive().unwrap().is_some() {}
        }
    }
    assert_eq!(n, 1000, "one allocation per publish (iceoryx2's loan)");
}

#[test]
fn background_publisher_and_csv_do_not_allocate() {
    let s = service("alloc-bg");
    let p = Publisher::open(&s, 2000, 16).unwrap();
    let mut sub = Subscriber::open(&s).unwrap();
    let mut bg = BackgroundPublisher::spawn(p, 1100).unwrap();
    let n = allocations(|| {
        for k in 0..1000 {
            bg.publish(&sample(k));
        }
    });
    assert_eq!(n, 0, "allocations in BackgroundPublisher::publish");
    assert_eq!(bg.dropped(), 0, "queue larger than the burst");
    let p = bg.finish().expect("thread returns the publisher");
    assert_eq!(p.error_count(), 0);
    let mut seq = Vec::new();
    while let Some(st) = sub.receive().unwrap() {
        seq.push(st.sequence);
    }
    assert_eq!(seq, (0..1000).collect::<Vec<_>>());

    let mut csv = CsvWriter::new(std::io::sink()).unwrap();
    csv.write_state(&sample(0)).unwrap();
    let n = allocations(|| {
        for k in 1..1000 {
            csv.write_state(&sample(k)).unwrap();
        }
    });
    assert_eq!(n, 0, "allocations writing CSV");
}

#[test]
fn a_full_queue_drops_and_counts_instead_of_blocking() {
    let s = service("alloc-full");
    let p = Publisher::open(&s, 10, 16).unwrap();
    let mut bg = BackgroundPublisher::spawn(p, 1).unwrap();
    for k in 0..10_000 {
        bg.publish(&sample(k));
    }
    // Whatever was not dropped gets published (no assumption on how many).
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    while bg.published() + bg.dropped() < 10_000 {
        assert!(std::time::Instant::now() < deadline, "queue never drained");
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    assert_eq!(bg.published() + bg.dropped(), 10_000);
    assert!(bg.published() >= 1);
    assert_eq!(bg.error_count(), 0);
    assert_eq!(bg.finish().unwrap().error_count(), 0);
}
