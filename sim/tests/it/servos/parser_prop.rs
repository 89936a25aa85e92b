//! Property tests of the Protocol 2.0 parser: arbitrary bytes never panic,
//! and valid packets surrounded by garbage are all found (bounded case
//! count so CI stays fast).

use ibvs_sim::servos::protocol::{Packet, ParseEvent, Parser, encode, parse_all, stuff, unstuff};
use proptest::prelude::*;

fn packet() -> impl Strategy<Value = Packet> {
    (
        0u8..=0xFE,
        prop_oneof![Just(0x01u8), Just(0x02), Just(0x03), Just(0x55), Just(0x83)],
        prop::collection::vec(
            prop_oneof![3 => any::<u8>(), 1 => Just(0xFFu8), 1 => Just(0xFDu8)],
            0..40,
        ),
    )
        .prop_map(|(id, instruction, params)| Packet {
            id,
            instruction,
            params,
        })
}

/// Garbage that cannot itself contain a header (so the packets found are
/// exactly the ones we put in), but may contain header fragments.
fn garbage() -> impl Strategy<Value = Vec<u8>> {
    prop::collection::vec(
        prop_oneof![any::<u8>(), Just(0xFFu8), Just(0xFDu8), Just(0x00u8)],
        0..30,
    )
    .prop_map(|mut g| {
        while let Some(p) = g.windows(4).position(|w| w == [0xFF, 0xFF, 0xFD, 0x00]) {
            g[p + 3] = 0x01;
        }
        g
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..600)) {
        let _ = parse_all(&bytes);
        let mut p = Parser::new();
        for chunk in bytes.chunks(7) {
            p.push(chunk);
            while p.next_event().is_some() {}
        }
    }

    #[test]
    fn stuffing_round_trips(body in prop::collection::vec(
        prop_oneof![any::<u8>(), Just(0xFFu8), Just(0xFDu8)], 0..64)) {
        let s = stuff(&body);
        prop_assert_eq!(unstuff(&s), body);
    }

    #[test]
    fn packets_in_garbage_are_found(
        items in prop::collection::vec((garbage(), packet()), 1..5),
        tail in garbage(),
        split in 1usize..16,
    ) {
        let mut stream = Vec::new();
        for (g, p) in &items {
            // A garbage byte right before a header may merge into a fake
            // header prefix; that is fine, the parser rescans.
            stream.extend_from_slice(g);
            stream.extend_from_slice(&encode(p.id, p.instruction, &p.params));
        }
        stream.extend_from_slice(&tail);
        let found: Vec<Packet> = parse_all(&stream)
            .into_iter()
            .filter_map(|e| match e { ParseEvent::Packet(p) => Some(p), _ => None })
            .collect();
        let want: Vec<Packet> = items.iter().map(|(_, p)| p.clone()).collect();
        prop_assert_eq!(&found, &want);

        // Same stream delivered in chunks: the packets come out as soon as
        // they are complete.
        let mut parser = Parser::new();
        let mut got = Vec::new();
        for chunk in stream.chunks(split) {
            parser.push(chunk);
            while let Some(e) = parser.next_event() {
                if let ParseEvent::Packet(p) = e { got.push(p); }
            }
        }
        while parser.pending() > 0 {
            parser.timeout();
            while let Some(e) = parser.next_event() {
                if let ParseEvent::Packet(p) = e { got.push(p); }
            }
        }
        prop_assert_eq!(&got, &want);
    }
}
