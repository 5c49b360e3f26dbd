//! The report as a sequence of blocks — headings, paragraphs, label/value facts, tables,
//! rows of pictures — that both the PDF and the HTML writer lay out. Nothing here knows a
//! page or a tag: what the report says is decided once, by `compose`, and is the same in
//! both formats.

/// A run of text: plain words, or a hash or command shown in a monospace font and never
/// broken across lines.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Text {
    /// Words, wrapped at spaces (and inside long paths where they must be).
    Plain(String),
    /// A hash, a key fingerprint or a command: monospace, kept on one line where it fits.
    Mono(String),
}

impl Text {
    /// The characters.
    pub(super) fn as_str(&self) -> &str {
        match self {
            Text::Plain(s) | Text::Mono(s) => s,
        }
    }
}

/// One label and its value.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Fact {
    /// What the value is.
    pub(super) label: String,
    /// The value.
    pub(super) value: Text,
}

impl Fact {
    /// A fact with a plain value.
    pub(super) fn plain(label: &str, value: impl Into<String>) -> Fact {
        Fact { label: label.to_string(), value: Text::Plain(value.into()) }
    }

    /// A fact whose value is a hash or a command.
    pub(super) fn mono(label: &str, value: impl Into<String>) -> Fact {
        Fact { label: label.to_string(), value: Text::Mono(value.into()) }
    }
}

/// A column of a table.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Column {
    /// Its heading.
    pub(super) title: String,
    /// What it holds.
    pub(super) kind: ColumnKind,
}

/// How a column is laid out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum ColumnKind {
    /// Wrapped words; the number is its share of the width left by the fixed columns.
    Words(f32),
    /// SHA-256 digests (64 hex digits): exactly as wide as one, in the monospace font.
    Hash,
    /// Short numbers, right-aligned, as wide as the given number of digits.
    Number(u8),
}

/// A table: a heading row (repeated on every page it spans) and rows of cells.
#[derive(Debug, Clone, PartialEq, Default)]
pub(super) struct Table {
    /// The columns.
    pub(super) columns: Vec<Column>,
    /// The rows, one cell per column.
    pub(super) rows: Vec<Vec<String>>,
}

/// A picture with its caption.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Figure {
    /// The picture as JPEG bytes.
    pub(super) jpeg: Vec<u8>,
    /// Its size in pixels.
    pub(super) width: u32,
    /// Its height in pixels.
    pub(super) height: u32,
    /// Caption lines.
    pub(super) caption: Vec<String>,
}

/// One block of the report.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Block {
    /// A warning shown in red and bold (the first line when verification failed).
    Alert(String),
    /// The report's title.
    Title(String),
    /// A section heading.
    Heading(String),
    /// A subsection heading.
    Subheading(String),
    /// A paragraph of words.
    Paragraph(String),
    /// A paragraph that stands out (the verification result when it passed).
    Strong(String),
    /// A paragraph in small grey type (references, notes).
    Note(String),
    /// Label/value pairs.
    Facts(Vec<Fact>),
    /// A table.
    Table(Table),
    /// A row (or rows) of pictures side by side.
    Figures(Vec<Figure>),
    /// The next block starts a new page (in print).
    PageBreak,
}

/// The whole report.
#[derive(Debug, Clone, PartialEq, Default)]
pub(super) struct Document {
    /// Its title (document metadata, page footers).
    pub(super) title: String,
    /// The footer text of every page, before the page number.
    pub(super) footer: String,
    /// Its blocks in order.
    pub(super) blocks: Vec<Block>,
}

/// The longest text shown in one piece; a longer one (only a hostile ledger has one: a path
/// is at most 4096 bytes) is cut, saying how much was left out. The CSV keeps it whole.
pub(super) const MAX_TEXT: usize = 8192;

/// Text made safe to show: control characters (which a hostile ledger can hold) become
/// U+FFFD, so no layout engine or terminal ever sees them, and text longer than
/// [`MAX_TEXT`] characters is cut.
pub(super) fn printable(s: &str) -> String {
    let n = s.chars().count();
    let mut out: String = s
        .chars()
        .take(if n > MAX_TEXT { MAX_TEXT - 192 } else { n })
        .map(|c| if c.is_control() { '\u{FFFD}' } else { c })
        .collect();
    if n > MAX_TEXT {
        out.push_str(&format!("… ({} more characters not shown)", n - (MAX_TEXT - 192)));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn printable_text_has_no_control_characters_and_a_bounded_length() {
        assert_eq!(printable("a\u{1b}[31mb\nc"), "a\u{FFFD}[31mb\u{FFFD}c");
        let long = "x".repeat(100_000);
        let p = printable(&long);
        assert!(p.chars().count() <= MAX_TEXT && p.ends_with("more characters not shown)"), "{}", p.len());
        assert_eq!(printable(&p), p);
    }
}
