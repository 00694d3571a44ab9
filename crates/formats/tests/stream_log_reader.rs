//! A stream log read some lines at a time (the web worker's steps) is the
//! log `StreamLog::parse` reads in one go, errors and their line numbers
//! included.

use lhgeo_formats::{FormatError, StreamLog, StreamLogReader};
use lhgeo_geometry::sim::{simulate, SceneConfig};

/// Reads `text` `lines` at a time; the log and the number of reads.
fn in_pieces(text: &str, lines: usize) -> (Result<StreamLog, FormatError>, usize) {
    let mut reader = match StreamLogReader::new(text) {
        Ok(r) => r,
        Err(e) => return (Err(e), 0),
    };
    let mut reads = 0;
    loop {
        reads += 1;
        let before = reader.bytes_read();
        match reader.read(text, lines) {
            Ok(Some(log)) => return (Ok(log), reads),
            Ok(None) => assert!(reader.bytes_read() > before, "a read with lines left made progress"),
            Err(e) => return (Err(e), reads),
        }
    }
}

#[test]
fn a_log_read_in_pieces_is_the_log_read_at_once() {
    let sim = simulate(&SceneConfig::preset_a());
    // blank lines, CRLF endings, an unknown record and no final newline
    let text = StreamLog::from_session(&sim.session).to_jsonl().replacen('\n', "\n\n", 3).replacen('\n', "\r\n", 9)
        + "{\"kind\":\"future-record\"}\r\n\r\n{\"kind\":\"sample-removed\",\"id\":0}";
    let whole = StreamLog::parse(&text).expect("parses");
    assert_eq!(whole.skipped_records, 1);
    let lines = text.lines().count();
    for step in [1, 7, 100, lines, lines + 1, usize::MAX] {
        let (log, reads) = in_pieces(&text, step);
        assert_eq!(log.as_ref(), Ok(&whole), "{step} lines at a time");
        assert_eq!(reads, lines.div_ceil(step).max(1), "{step} lines at a time");
    }
}

#[test]
fn an_error_names_the_same_line_in_pieces() {
    let sim = simulate(&SceneConfig::preset_a());
    let mut lines: Vec<String> = StreamLog::from_session(&sim.session).to_jsonl().lines().map(str::to_string).collect();
    lines[40] = "{\"kind\":\"angles\",\"t\":1}".into();
    let text = lines.join("\r\n");
    let whole = StreamLog::parse(&text).expect_err("line 41 is bad").to_string();
    assert!(whole.contains("line 41"), "{whole}");
    for step in [1, 3, 40, 41, 1000] {
        assert_eq!(in_pieces(&text, step).0.expect_err("bad").to_string(), whole, "{step} lines at a time");
    }
    // nothing but blank lines: no header, as in one go
    assert_eq!(
        in_pieces("\n \n", 1).0.expect_err("empty").to_string(),
        StreamLog::parse("\n \n").unwrap_err().to_string()
    );
}
