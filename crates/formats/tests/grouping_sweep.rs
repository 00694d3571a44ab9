//! `StreamLog::to_session` finds each mark's packets by binary search; here
//! it is checked against the plain definition (every packet tested against
//! every mark, file order kept) on random logs: times in and out of order,
//! ties, marks overlapping, nested, empty and removed, static and moving
//! roles, plain and matched packets.

use lhgeo_formats::grouping::{average_static, group_moving, is_static_role};
use lhgeo_formats::stream_log::MarkReport;
use lhgeo_formats::*;
use lhgeo_geometry::{BsVectors, Lh1Angles, SampleRole, Session};
use proptest::prelude::*;

/// The definition: O(marks × packets).
fn reference(log: &StreamLog, opts: &GroupingOptions) -> (Session, Vec<MarkReport>) {
    let packets = log.packets();
    let mut session = Session { deck: log.header.deck, samples: Vec::new() };
    let mut reports = Vec::new();
    for mark in log.active_marks() {
        let inside: Vec<AnglePacket> =
            packets.iter().filter(|p| p.time_s >= mark.start_s && p.time_s <= mark.end_s).copied().collect();
        let mut report = MarkReport { mark, packets: inside.len(), samples: 0, problem: None };
        if inside.is_empty() {
            report.problem = Some("no packets in its time range".into());
        } else if is_static_role(mark.role) {
            let avg = average_static(&inside, mark.role, opts);
            if avg.sample.angles.len() >= opts.min_bs {
                report.samples = 1;
                session.samples.push(avg.sample);
            } else {
                report.problem = Some(format!(
                    "{} base station(s) with ≥ {} good packets, need {}",
                    avg.sample.angles.len(),
                    opts.static_min_packets_per_bs,
                    opts.min_bs
                ));
            }
        } else {
            let samples = group_moving(&inside, mark.role, opts);
            report.samples = samples.len();
            if samples.is_empty() {
                report.problem = Some(format!("no group with ≥ {} base stations", opts.min_bs));
            }
            session.samples.extend(samples);
        }
        reports.push(report);
    }
    (session, reports)
}

fn role() -> impl Strategy<Value = SampleRole> {
    proptest::sample::select(vec![
        SampleRole::Origin,
        SampleRole::XAxis,
        SampleRole::XyPlane,
        SampleRole::Space,
        SampleRole::Verification,
    ])
}

/// Times on a 5 ms grid (ties are common), optionally shuffled.
fn log() -> impl Strategy<Value = StreamLog> {
    let packet = (0u32..400, 0u8..6, -1.0f64..1.0, proptest::option::weighted(0.2, (0u8..4, 1u8..4)));
    let mark = (proptest::option::of(0u64..6), role(), 0u32..400, 0u32..120);
    (proptest::collection::vec(packet, 0..300), proptest::collection::vec(mark, 0..12), any::<bool>(), 0u64..6)
        .prop_map(|(mut packets, marks, sorted, removed)| {
            if sorted {
                packets.sort_by_key(|p| p.0);
            }
            let mut records: Vec<StreamRecord> = packets
                .into_iter()
                .map(|(t, bs, x, g)| {
                    StreamRecord::Angles(AnglePacket {
                        time_s: t as f64 * 0.005,
                        bs,
                        angles: BsVectors([Lh1Angles { horizontal: x, vertical: -x }; 4]),
                        matched: g.map(|(id, count)| MatchedGroup { id, count }),
                    })
                })
                .collect();
            for (id, role, start, len) in marks {
                let (start_s, end_s) = (start as f64 * 0.005, (start + len) as f64 * 0.005);
                records.push(StreamRecord::Sample(SampleMark { id, role, start_s, end_s }));
            }
            records.push(StreamRecord::SampleRemoved { id: removed });
            StreamLog { header: Default::default(), records, skipped_records: 0 }
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, .. ProptestConfig::default() })]

    #[test]
    fn binary_search_grouping_equals_the_definition(log in log(), min_bs in 1usize..3) {
        let opts = GroupingOptions { min_bs, static_min_packets_per_bs: 1, ..Default::default() };
        prop_assert_eq!(log.to_session(&opts), reference(&log, &opts));
        let opts = GroupingOptions { auto_window: true, ..Default::default() };
        prop_assert_eq!(log.to_session(&opts), reference(&log, &opts));
    }
}

#[test]
fn overlapping_marks_are_bounded_with_a_reason() {
    let packets = 1000;
    let mut records: Vec<StreamRecord> = (0..packets)
        .map(|i| {
            StreamRecord::Angles(AnglePacket {
                time_s: i as f64 * 0.001,
                bs: (i % 4) as u8,
                angles: BsVectors([Lh1Angles { horizontal: 0.1, vertical: 0.2 }; 4]),
                matched: None,
            })
        })
        .collect();
    // 2 000 marks over the whole log: 2 million packets to group from 1 000.
    records
        .extend((0..2000).map(|_| {
            StreamRecord::Sample(SampleMark { id: None, role: SampleRole::Space, start_s: 0.0, end_s: 10.0 })
        }));
    let log = StreamLog { header: Default::default(), records, skipped_records: 0 };
    let (_, reports) = log.to_session(&GroupingOptions::default());
    let limit = 1 << 20;
    let grouped = reports.iter().filter(|r| r.problem.is_none()).count();
    assert_eq!(grouped, limit / packets, "marks grouped until the bound");
    let skipped = reports.last().unwrap().problem.as_deref().unwrap();
    assert!(skipped.starts_with("skipped: the marks overlap so much"), "{skipped}");
    assert!(skipped.contains("1048576"), "{skipped}");
}
