//! A cflib session YAML read some samples at a time (the web worker's
//! steps, so that Cancel lands between them) is the session
//! `parse_session_yaml` reads in one go, errors and their lines included,
//! also when the fast block scanner gives up late and the parser reads the
//! text again.

use lhgeo_formats::{parse_session_yaml, write_session_yaml, FormatError, SessionYamlReader};
use lhgeo_geometry::sim::{simulate, SceneConfig};
use lhgeo_geometry::Session;

/// Reads `text` `samples` at a time: the result, the number of reads and
/// the fractions reported after each read that was not the last.
fn in_steps(text: &str, samples: usize) -> (Result<Session, FormatError>, usize, Vec<f32>) {
    let mut reader = match SessionYamlReader::new(text.to_owned()) {
        Ok(r) => r,
        Err(e) => return (Err(e), 0, vec![]),
    };
    let (mut reads, mut fractions) = (0, vec![]);
    loop {
        reads += 1;
        if let Some(out) = reader.read(samples) {
            return (out, reads, fractions);
        }
        fractions.push(reader.fraction());
    }
}

fn simulated() -> (Session, String) {
    let sim = simulate(&SceneConfig::preset_a());
    let text = write_session_yaml(&sim.session).expect("one origin sample");
    (parse_session_yaml(&text).expect("reads"), text)
}

#[test]
fn a_session_read_in_steps_is_the_session_read_at_once() {
    let (whole, text) = simulated();
    let n = whole.samples.len();
    assert!(n > 50, "a session worth stepping through ({n} samples)");
    for step in [1, 7, 50, n, usize::MAX] {
        let (session, reads, fractions) = in_steps(&text, step);
        assert_eq!(session.as_ref(), Ok(&whole), "{step} samples at a time");
        // the origin is read with the keys around it; the lists' samples in steps
        let listed = n - 1;
        assert!(reads >= listed.div_ceil(step), "{step} samples at a time: {reads} reads");
        assert!(reads <= listed.div_ceil(step) + 2, "{step} samples at a time: {reads} reads");
        assert!(fractions.windows(2).all(|w| w[0] <= w[1]), "the fraction only grows: {fractions:?}");
        assert!(fractions.iter().all(|f| (0.0..=1.0).contains(f)), "{fractions:?}");
    }
    let (_, _, fractions) = in_steps(&text, 1);
    assert!(fractions.iter().any(|f| *f > 0.5), "the fraction follows the reading");
}

#[test]
fn errors_in_steps_are_the_errors_read_at_once() {
    let (_, text) = simulated();
    let lines: Vec<&str> = text.lines().collect();
    let late = lines.len() * 3 / 4;
    let cases = [
        // a field error late in a list: reading goes on, the error is reported
        text.replacen("- - ", "- - nonsense\n  - ", 1),
        lines
            .iter()
            .enumerate()
            .map(|(i, l)| if i == late && l.trim_start().starts_with("- ") { "  - oops: [" } else { l })
            .collect::<Vec<_>>()
            .join("\n"),
        // cut short inside a sample
        text[..text.len() * 2 / 3].to_owned(),
        // a duplicate key (fatal)
        text.replacen("  x_axis:", "  xy_plane: []\n  xy_plane:", 1),
        // a second version key after the data
        format!("{text}file_type_version: 1\n"),
        // not a mapping at all
        "- 1\n- 2\n".to_owned(),
        String::new(),
    ];
    for (k, case) in cases.iter().enumerate() {
        let whole = parse_session_yaml(case);
        for step in [1, 5, usize::MAX] {
            let (stepped, _, _) = in_steps(case, step);
            assert_eq!(format!("{stepped:?}"), format!("{whole:?}"), "case {k}, {step} samples at a time");
        }
    }
}

#[test]
fn the_parser_reads_again_when_the_block_scanner_gives_up_late() {
    let (whole, text) = simulated();
    // a flow list with content near the end is outside the fast scanner's
    // subset (its bytes are not, so it is tried): it gives up there, after
    // many steps, and the parser starts again from the top
    let sample = "  - !LhCfPoseSample\n";
    let at = text[..text.len() * 9 / 10].rfind(sample).expect("a late sample") + sample.len();
    let late = format!("{}    note: [1, 2]\n{}", &text[..at], &text[at..]);
    assert_eq!(parse_session_yaml(&late).as_ref(), Ok(&whole));
    let (stepped, reads, _) = in_steps(&late, 10);
    assert_eq!(stepped.as_ref(), Ok(&whole));
    // one pass takes (n - 1) / 10 reads; the scanner's pass read 9/10 of the text first
    let one_pass = (whole.samples.len() - 1).div_ceil(10);
    assert!(reads > one_pass * 3 / 2, "read twice, in steps both times ({reads} reads, one pass {one_pass})");
}
