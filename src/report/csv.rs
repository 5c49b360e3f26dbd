//! The per-file table beside the report (`REPORT.csv`): one row per input and output record,
//! in record order, with its size, SHA-256, view, frame and table hashes — the whole of a
//! daemon's day in a form a spreadsheet or a script can check against the files.
//!
//! RFC 4180: comma-separated, CRLF line ends, every text field quoted with `"` doubled. A
//! text field that a spreadsheet would run as a formula (starting with `=`, `+`, `-`, `@`, a
//! tab or a carriage return) gets a leading `'`, as OWASP advises for CSV injection: a hostile
//! ledger's path never becomes a formula.

use super::case::{Case, Input, Output};

const HEADER: &str = "record,time,kind,path,bytes,sha256,camera,view,frame,frame_time_s,frame_sha256,input_record,lut_sha256,chroma_lut_sha256";

fn quoted(s: &str) -> String {
    let guarded = match s.chars().next() {
        Some('=' | '+' | '-' | '@' | '\t' | '\r') => format!("'{s}"),
        _ => s.to_string(),
    };
    format!("\"{}\"", guarded.replace('"', "\"\""))
}

fn opt<T: ToString>(v: Option<T>) -> String {
    v.map(|x| x.to_string()).unwrap_or_default()
}

fn input_row(i: &Input) -> String {
    [
        i.seq.to_string(),
        quoted(&i.time),
        quoted("input"),
        quoted(&i.path),
        opt(i.size),
        quoted(i.sha256.as_deref().unwrap_or_default()),
        quoted(i.camera.as_deref().unwrap_or_default()),
        String::new(),
        String::new(),
        String::new(),
        String::new(),
        String::new(),
        String::new(),
        String::new(),
    ]
    .join(",")
}

fn output_row(c: &Case, o: &Output) -> String {
    let input = o.input.and_then(|i| c.inputs.get(i));
    [
        o.seq.to_string(),
        quoted(&o.time),
        quoted("output"),
        quoted(&o.path),
        opt(o.size),
        quoted(&o.sha256),
        quoted(input.and_then(|i| i.camera.as_deref()).unwrap_or_default()),
        quoted(&o.view),
        opt(o.frame),
        opt(o.frame_time),
        quoted(o.frame_sha256.as_deref().unwrap_or_default()),
        opt(input.map(|i| i.seq)),
        quoted(o.lut_sha256.as_deref().unwrap_or_default()),
        quoted(o.chroma_lut_sha256.as_deref().unwrap_or_default()),
    ]
    .join(",")
}

/// The CSV text of every input and output of `c`.
pub(super) fn table(c: &Case) -> String {
    let mut rows: Vec<(u64, String)> = c.inputs.iter().map(|i| (i.seq, input_row(i))).collect();
    rows.extend(c.outputs.iter().map(|o| (o.seq, output_row(c, o))));
    rows.sort_by_key(|r| r.0);
    let mut out = String::with_capacity(rows.len() * 300 + HEADER.len() + 2);
    out.push_str(HEADER);
    out.push_str("\r\n");
    for (_, r) in rows {
        out.push_str(&r);
        out.push_str("\r\n");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::quoted;

    #[test]
    fn text_is_quoted_and_never_a_formula() {
        assert_eq!(quoted("a,b"), "\"a,b\"");
        assert_eq!(quoted("say \"hi\""), "\"say \"\"hi\"\"\"");
        assert_eq!(quoted("=HYPERLINK(\"x\")"), "\"'=HYPERLINK(\"\"x\"\")\"");
        assert_eq!(quoted("-1"), "\"'-1\"");
        assert_eq!(quoted("line\nbreak"), "\"line\nbreak\"");
    }
}
