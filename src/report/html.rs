//! The report as one self-contained HTML file: styles inline, pictures as `data:` URIs, no
//! script and nothing fetched; printable (A4 margins, page breaks before the results and the
//! appendix, table headings repeated). Every piece of ledger text is escaped (`&`, `<`, `>`,
//! `"`, `'`), so a hostile path such as `<script>…` is shown, never run.

use super::document::{printable, Block, ColumnKind, Document, Fact, Figure, Table, Text};
use base64::Engine;

const STYLE: &str = "\
body{font-family:'DejaVu Sans',Verdana,Arial,sans-serif;color:#222;max-width:50em;margin:2em auto;padding:0 1em;font-size:10pt;line-height:1.35}\
h1{color:#143769;font-size:19pt;margin:.2em 0 .6em}\
h2{color:#143769;font-size:13pt;border-bottom:1px solid #ccc;margin:1.4em 0 .5em;page-break-after:avoid}\
h3{font-size:10.5pt;margin:1em 0 .3em;page-break-after:avoid}\
p{margin:.3em 0 .5em}\
p.ok{color:#006428;font-weight:bold;font-size:10.5pt}\
p.note{font-size:8pt;color:#555;margin:.2em 0}\
.alert{color:#be0000;font-weight:bold;font-size:11pt;border-top:2px solid #be0000;border-bottom:2px solid #be0000;padding:.3em 0;margin:.4em 0 .8em}\
table{border-collapse:collapse;width:100%;margin:.3em 0 .8em}\
table.facts td{vertical-align:top;padding:.1em .4em .1em 0;font-size:8.5pt}\
table.facts td.label{font-weight:bold;color:#555;width:12em}\
table.grid{font-size:7.5pt}\
table.grid th{text-align:left;color:#555;border-bottom:1px solid #777;padding:.1em .5em .1em 0}\
table.grid td{border-bottom:1px solid #ddd;padding:.1em .5em .1em 0;vertical-align:top;word-break:break-all}\
td.num,th.num{text-align:right}\
code,.mono{font-family:'DejaVu Sans Mono',Menlo,Consolas,monospace;white-space:nowrap}\
.figures{display:flex;flex-wrap:wrap;gap:10px;margin:.4em 0 .8em}\
figure{margin:0;page-break-inside:avoid}\
figure img{display:block;border:1px solid #ccc}\
figcaption{font-size:7pt;color:#555;max-width:240px}\
.break{page-break-before:always}\
footer{font-size:8pt;color:#555;border-top:1px solid #ccc;margin-top:2em;padding-top:.3em}\
@media print{body{margin:0;max-width:none;font-size:9.5pt}@page{size:A4;margin:18mm}thead{display:table-header-group}tr{page-break-inside:avoid}}";

/// `s` made printable (no control characters, bounded length) with the characters HTML
/// gives a meaning escaped.
pub(super) fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in printable(s).chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

fn text(t: &Text) -> String {
    match t {
        Text::Plain(s) => escape(s),
        Text::Mono(s) => format!("<code>{}</code>", escape(s)),
    }
}

fn facts(out: &mut String, f: &[Fact]) {
    out.push_str("<table class=\"facts\">");
    for fact in f {
        out.push_str(&format!(
            "<tr><td class=\"label\">{}</td><td>{}</td></tr>",
            escape(&fact.label),
            text(&fact.value)
        ));
    }
    out.push_str("</table>\n");
}

fn table(out: &mut String, t: &Table) {
    out.push_str("<table class=\"grid\"><thead><tr>");
    for c in &t.columns {
        let class = if matches!(c.kind, ColumnKind::Number(_)) { " class=\"num\"" } else { "" };
        out.push_str(&format!("<th{class}>{}</th>", escape(&c.title)));
    }
    out.push_str("</tr></thead><tbody>\n");
    for row in &t.rows {
        out.push_str("<tr>");
        for (i, c) in t.columns.iter().enumerate() {
            let cell = row.get(i).map(String::as_str).unwrap_or_default();
            match c.kind {
                ColumnKind::Hash => out.push_str(&format!("<td><code>{}</code></td>", escape(cell))),
                ColumnKind::Number(_) => out.push_str(&format!("<td class=\"num\">{}</td>", escape(cell))),
                ColumnKind::Words(_) => out.push_str(&format!("<td>{}</td>", escape(cell))),
            }
        }
        out.push_str("</tr>\n");
    }
    out.push_str("</tbody></table>\n");
}

fn figures(out: &mut String, figs: &[Figure]) {
    out.push_str("<div class=\"figures\">");
    for f in figs {
        let data = base64::engine::general_purpose::STANDARD.encode(&f.jpeg);
        let alt = escape(&f.caption.join(", "));
        out.push_str(&format!(
            "<figure><img src=\"data:image/jpeg;base64,{data}\" width=\"{}\" height=\"{}\" alt=\"{alt}\"><figcaption>{}</figcaption></figure>",
            f.width,
            f.height,
            f.caption.iter().map(|c| escape(c)).collect::<Vec<_>>().join("<br>")
        ));
    }
    out.push_str("</div>\n");
}

/// `doc` as one HTML file.
pub(super) fn render(doc: &Document, creator: &str) -> Vec<u8> {
    let mut out = String::new();
    out.push_str("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">");
    out.push_str("<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; img-src data:; style-src 'unsafe-inline'\">");
    out.push_str(&format!("<meta name=\"generator\" content=\"{}\">", escape(creator)));
    out.push_str(&format!("<title>{}</title><style>{STYLE}</style></head>\n<body>\n", escape(&doc.title)));
    for b in &doc.blocks {
        match b {
            Block::Alert(s) => out.push_str(&format!("<p class=\"alert\">{}</p>\n", escape(s))),
            Block::Title(s) => out.push_str(&format!("<h1>{}</h1>\n", escape(s))),
            Block::Heading(s) => out.push_str(&format!("<h2>{}</h2>\n", escape(s))),
            Block::Subheading(s) => out.push_str(&format!("<h3>{}</h3>\n", escape(s))),
            Block::Paragraph(s) => out.push_str(&format!("<p>{}</p>\n", escape(s))),
            Block::Strong(s) => out.push_str(&format!("<p class=\"ok\">{}</p>\n", escape(s))),
            Block::Note(s) => out.push_str(&format!("<p class=\"note\">{}</p>\n", escape(s))),
            Block::Facts(f) => facts(&mut out, f),
            Block::Table(t) => table(&mut out, t),
            Block::Figures(f) => figures(&mut out, f),
            Block::PageBreak => out.push_str("<div class=\"break\"></div>\n"),
        }
    }
    out.push_str(&format!("<footer>{}</footer>\n</body></html>\n", escape(&doc.footer)));
    out.into_bytes()
}
