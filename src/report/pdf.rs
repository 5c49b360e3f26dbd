//! The report as PDF, with `krilla`: A4 pages laid out from the [`Document`]'s blocks, text in
//! DejaVu Sans and DejaVu Sans Mono embedded (subset) from `assets/fonts/`, so the text —
//! every hash included — is selectable and copyable. Hashes are set in the monospace font at a
//! size where 64 hex digits fit their column, never broken; tables repeat their heading on
//! each page; every page carries the footer and "page N of M"; the headings form the PDF's
//! outline.
//!
//! Deterministic: no creation date is written and krilla derives the document's identifiers
//! from its content, so the same document gives the same bytes.

use super::document::{printable, Block, ColumnKind, Document, Fact, Figure, Table, Text};
use crate::error::{Error, Result};
use krilla::color::rgb;
use krilla::destination::XyzDestination;
use krilla::geom::{PathBuilder, Point, Size, Transform};
use krilla::image::Image;
use krilla::metadata::Metadata;
use krilla::num::NormalizedF32;
use krilla::outline::{Outline, OutlineNode};
use krilla::page::PageSettings;
use krilla::paint::{Fill, Stroke};
use krilla::text::{Font, TextDirection};
use std::collections::HashMap;

static SANS: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
static SANS_BOLD: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans-Bold.ttf");
static MONO: &[u8] = include_bytes!("../../assets/fonts/DejaVuSansMono.ttf");

const PAGE_W: f32 = 595.276;
const PAGE_H: f32 = 841.89;
const LEFT: f32 = 54.0;
const RIGHT: f32 = PAGE_W - 54.0;
const WIDTH: f32 = RIGHT - LEFT;
const TOP: f32 = 54.0;
const BOTTOM: f32 = PAGE_H - 62.0;
const LABEL_W: f32 = 138.0;
const GAP: f32 = 7.0;

/// A face of the embedded fonts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Face {
    Sans,
    Bold,
    Mono,
}

/// A colour, RGB.
type Colour = (u8, u8, u8);
const INK: Colour = (34, 34, 34);
const GREY: Colour = (90, 90, 90);
const RED: Colour = (190, 0, 0);
const BLUE: Colour = (20, 55, 105);
const GREEN: Colour = (0, 100, 40);
const RULE: Colour = (200, 200, 200);

/// A style: face, size in points, colour.
#[derive(Debug, Clone, Copy)]
struct Style {
    face: Face,
    size: f32,
    colour: Colour,
}

impl Style {
    fn leading(&self) -> f32 {
        self.size * 1.3
    }
}

const BODY: Style = Style { face: Face::Sans, size: 9.5, colour: INK };
const NOTE: Style = Style { face: Face::Sans, size: 7.8, colour: GREY };
const LABEL: Style = Style { face: Face::Bold, size: 8.2, colour: GREY };
const VALUE: Style = Style { face: Face::Sans, size: 8.4, colour: INK };
const VALUE_MONO: Style = Style { face: Face::Mono, size: 8.4, colour: INK };
const CELL: Style = Style { face: Face::Sans, size: 7.2, colour: INK };
const CELL_MONO: Style = Style { face: Face::Mono, size: 7.2, colour: INK };
const CELL_HEAD: Style = Style { face: Face::Bold, size: 7.2, colour: GREY };
const CAPTION: Style = Style { face: Face::Sans, size: 6.8, colour: GREY };

/// Advance widths of one face, from its `hmtx` table.
struct Metrics {
    face: ttf_parser::Face<'static>,
    per_em: f32,
    ascii: [f32; 128],
    other: std::cell::RefCell<HashMap<char, f32>>,
}

impl Metrics {
    fn new(bytes: &'static [u8]) -> Result<Metrics> {
        let face = ttf_parser::Face::parse(bytes, 0).map_err(|e| Error::Internal(format!("embedded font: {e}")))?;
        let per_em = face.units_per_em() as f32;
        let mut m = Metrics { face, per_em, ascii: [0.0; 128], other: Default::default() };
        for c in 0u8..128 {
            let w = m.lookup(c as char);
            if let Some(slot) = m.ascii.get_mut(c as usize) {
                *slot = w;
            }
        }
        Ok(m)
    }

    fn lookup(&self, c: char) -> f32 {
        let g = self.face.glyph_index(c).unwrap_or(ttf_parser::GlyphId(0));
        self.face.glyph_hor_advance(g).unwrap_or(0) as f32 / self.per_em
    }

    /// Width in ems.
    fn em(&self, s: &str) -> f32 {
        s.chars()
            .map(|c| match self.ascii.get(c as usize) {
                Some(w) if (c as u32) < 128 => *w,
                _ => *self.other.borrow_mut().entry(c).or_insert_with(|| self.lookup(c)),
            })
            .sum()
    }
}

struct Fonts {
    sans: Metrics,
    bold: Metrics,
    mono: Metrics,
}

impl Fonts {
    fn width(&self, face: Face, s: &str, size: f32) -> f32 {
        let m = match face {
            Face::Sans => &self.sans,
            Face::Bold => &self.bold,
            Face::Mono => &self.mono,
        };
        m.em(s) * size
    }

    /// `s` broken into lines no wider than `w`: at spaces, and a word too long for a line
    /// after a `/`, `_`, `-` or `.` where one fits, else anywhere.
    fn wrap(&self, s: &str, st: Style, w: f32) -> Vec<String> {
        let mut lines = Vec::new();
        let mut line = String::new();
        for word in printable(s).split(' ') {
            let candidate = if line.is_empty() { word.to_string() } else { format!("{line} {word}") };
            if self.width(st.face, &candidate, st.size) <= w {
                line = candidate;
                continue;
            }
            if !line.is_empty() {
                lines.push(std::mem::take(&mut line));
            }
            let mut rest = word.to_string();
            while self.width(st.face, &rest, st.size) > w {
                let cut = self.cut(&rest, st, w);
                let tail = rest.split_off(cut);
                lines.push(rest);
                rest = tail;
            }
            line = rest;
        }
        lines.push(line);
        lines
    }

    /// Where to cut a word too wide for `w` (a char boundary, at least one char in).
    fn cut(&self, word: &str, st: Style, w: f32) -> usize {
        let mut fit = 0usize;
        let mut acc = 0.0;
        for (i, c) in word.char_indices() {
            acc += self.width(st.face, c.encode_utf8(&mut [0; 4]), st.size);
            if acc > w {
                break;
            }
            fit = i + c.len_utf8();
        }
        let fit = fit.max(word.chars().next().map_or(1, char::len_utf8));
        let head = word.get(..fit).unwrap_or(word);
        match head.rfind(['/', '_', '-', '.']) {
            Some(p) if p + 1 >= fit / 2 && p + 1 < word.len() => p + 1,
            _ => fit,
        }
    }
}

/// What is drawn on a page.
enum Op {
    Text { x: f32, y: f32, style: Style, text: String },
    Image { x: f32, y: f32, w: f32, h: f32, image: usize },
    Rule { x1: f32, x2: f32, y: f32, width: f32, colour: Colour },
}

struct Layout<'a> {
    fonts: &'a Fonts,
    pages: Vec<Vec<Op>>,
    y: f32,
    images: Vec<Image>,
    outline: Vec<(u8, String, usize, f32)>,
}

impl Layout<'_> {
    fn page(&mut self) -> &mut Vec<Op> {
        if self.pages.is_empty() {
            self.pages.push(Vec::new());
        }
        let n = self.pages.len() - 1;
        &mut self.pages[n]
    }

    fn new_page(&mut self) {
        self.pages.push(Vec::new());
        self.y = TOP;
    }

    fn at_top(&self) -> bool {
        self.y <= TOP + 0.01
    }

    /// Starts a new page unless `h` points still fit.
    fn need(&mut self, h: f32) {
        if self.y + h > BOTTOM && !self.at_top() {
            self.new_page();
        }
    }

    fn text(&mut self, x: f32, y: f32, style: Style, text: String) {
        if !text.is_empty() {
            self.page().push(Op::Text { x, y, style, text });
        }
    }

    fn rule(&mut self, x1: f32, x2: f32, y: f32, width: f32, colour: Colour) {
        self.page().push(Op::Rule { x1, x2, y, width, colour });
    }

    /// Wrapped lines at the cursor, the cursor moved below them.
    fn lines(&mut self, s: &str, st: Style, x: f32, w: f32) {
        for line in self.fonts.wrap(s, st, w) {
            self.need(st.leading());
            let y = self.y + st.size;
            self.text(x, y, st, line);
            self.y += st.leading();
        }
    }

    fn heading(&mut self, s: &str, st: Style, before: f32, keep: f32, level: u8) {
        if !self.at_top() {
            self.y += before;
        }
        self.need(keep);
        let page = self.pages.len().saturating_sub(1);
        self.outline.push((level, s.to_string(), page, self.y));
        self.lines(s, st, LEFT, WIDTH);
        if level == 1 {
            let y = self.y;
            self.rule(LEFT, RIGHT, y, 0.6, RULE);
            self.y += 5.0;
        } else {
            self.y += 2.0;
        }
    }

    fn facts(&mut self, facts: &[Fact]) {
        let vw = WIDTH - LABEL_W;
        let laid: Vec<(Vec<String>, Vec<String>, Style)> = facts
            .iter()
            .map(|f| {
                let vs = match f.value {
                    Text::Plain(_) => VALUE,
                    Text::Mono(_) => VALUE_MONO,
                };
                (self.fonts.wrap(&f.label, LABEL, LABEL_W - 8.0), self.fonts.wrap(f.value.as_str(), vs, vw), vs)
            })
            .collect();
        let lead = VALUE.leading().max(LABEL.leading());
        // A short block of facts is kept on one page.
        let total: f32 = laid.iter().map(|(l, v, _)| l.len().max(v.len()) as f32 * lead).sum();
        if total <= (BOTTOM - TOP) / 3.0 {
            self.need(total);
        }
        for (label, value, vs) in laid {
            let n = label.len().max(value.len());
            if n as f32 * lead <= BOTTOM - TOP {
                self.need(n as f32 * lead);
            }
            for k in 0..n {
                self.need(lead);
                let y = self.y + vs.size;
                if let Some(l) = label.get(k) {
                    self.text(LEFT, y, LABEL, l.clone());
                }
                if let Some(v) = value.get(k) {
                    self.text(LEFT + LABEL_W, y, vs, v.clone());
                }
                self.y += lead;
            }
        }
        self.y += 5.0;
    }

    fn column_widths(&self, t: &Table) -> Vec<f32> {
        let fixed: Vec<Option<f32>> = t
            .columns
            .iter()
            .map(|c| match c.kind {
                ColumnKind::Hash => Some(self.fonts.width(Face::Mono, &"0".repeat(64), CELL_MONO.size) + 1.0),
                ColumnKind::Number(n) => Some(self.fonts.width(Face::Sans, &"0".repeat(n as usize), CELL.size) + 1.0),
                ColumnKind::Words(_) => None,
            })
            .collect();
        let gaps = GAP * t.columns.len().saturating_sub(1) as f32;
        let left = (WIDTH - gaps - fixed.iter().flatten().sum::<f32>()).max(40.0);
        let shares: f32 = t
            .columns
            .iter()
            .map(|c| match c.kind {
                ColumnKind::Words(s) => s.max(0.01),
                _ => 0.0,
            })
            .sum();
        t.columns
            .iter()
            .zip(&fixed)
            .map(|(c, f)| match (c.kind, f) {
                (ColumnKind::Words(s), _) => left * s.max(0.01) / shares.max(0.01),
                (_, Some(w)) => *w,
                _ => 40.0,
            })
            .collect()
    }

    fn table_head(&mut self, t: &Table, widths: &[f32]) {
        let mut x = LEFT;
        let y = self.y + CELL_HEAD.size;
        for (c, w) in t.columns.iter().zip(widths) {
            let tw = self.fonts.width(CELL_HEAD.face, &c.title, CELL_HEAD.size);
            let at = if matches!(c.kind, ColumnKind::Number(_)) { x + w - tw } else { x };
            self.text(at, y, CELL_HEAD, c.title.clone());
            x += w + GAP;
        }
        self.y += CELL_HEAD.leading() + 1.0;
        let y = self.y - 2.0;
        self.rule(LEFT, RIGHT, y, 0.5, GREY);
    }

    fn table(&mut self, t: &Table) {
        let widths = self.column_widths(t);
        let lead = CELL.leading();
        self.need(CELL_HEAD.leading() + 3.0 * lead);
        self.table_head(t, &widths);
        for row in &t.rows {
            let cells: Vec<(Vec<String>, Style)> = t
                .columns
                .iter()
                .zip(&widths)
                .enumerate()
                .map(|(i, (c, w))| {
                    let s = row.get(i).map(String::as_str).unwrap_or_default();
                    let st = if c.kind == ColumnKind::Hash { CELL_MONO } else { CELL };
                    (self.fonts.wrap(s, st, *w), st)
                })
                .collect();
            let n = cells.iter().map(|c| c.0.len()).max().unwrap_or(1).max(1);
            let h = n as f32 * lead + 2.0;
            if self.y + h > BOTTOM {
                self.new_page();
                self.table_head(t, &widths);
            }
            let mut x = LEFT;
            for ((lines, st), (c, w)) in cells.into_iter().zip(t.columns.iter().zip(&widths)) {
                for (k, l) in lines.into_iter().enumerate() {
                    let y = self.y + st.size + k as f32 * lead;
                    let at = if matches!(c.kind, ColumnKind::Number(_)) {
                        x + w - self.fonts.width(st.face, &l, st.size)
                    } else {
                        x
                    };
                    self.text(at, y, st, l);
                }
                x += w + GAP;
            }
            self.y += h;
            let y = self.y - 1.0;
            self.rule(LEFT, RIGHT, y, 0.25, RULE);
        }
        self.y += 6.0;
    }

    fn figures(&mut self, figs: &[Figure]) -> Result<()> {
        let mut row: Vec<(usize, f32, f32, &Figure)> = Vec::new();
        let mut used = 0.0;
        for f in figs {
            let w = (f.width as f32 * 0.62).min(150.0);
            let h = w * f.height as f32 / f.width.max(1) as f32;
            if used + w > WIDTH && !row.is_empty() {
                self.figure_row(&row);
                row.clear();
                used = 0.0;
            }
            let image = Image::from_jpeg(f.jpeg.clone().into(), true)
                .map_err(|e| Error::Internal(format!("thumbnail: {e}")))?;
            self.images.push(image);
            row.push((self.images.len() - 1, w, h, f));
            used += w + 10.0;
        }
        if !row.is_empty() {
            self.figure_row(&row);
        }
        Ok(())
    }

    fn figure_row(&mut self, row: &[(usize, f32, f32, &Figure)]) {
        let captions: Vec<Vec<String>> = row
            .iter()
            .map(|(_, w, _, f)| f.caption.iter().flat_map(|c| self.fonts.wrap(c, CAPTION, *w)).collect())
            .collect();
        let img_h = row.iter().map(|r| r.2).fold(0.0, f32::max);
        let cap_h = captions.iter().map(Vec::len).max().unwrap_or(0) as f32 * CAPTION.leading();
        self.need(img_h + cap_h + 10.0);
        let top = self.y + 2.0;
        let mut x = LEFT;
        for ((image, w, h, _), caps) in row.iter().zip(captions) {
            self.page().push(Op::Image { x, y: top, w: *w, h: *h, image: *image });
            for (k, c) in caps.into_iter().enumerate() {
                let y = top + h + 2.0 + CAPTION.size + k as f32 * CAPTION.leading();
                self.text(x, y, CAPTION, c);
            }
            x += w + 10.0;
        }
        self.y = top + img_h + cap_h + 10.0;
    }

    fn block(&mut self, b: &Block) -> Result<()> {
        match b {
            Block::Alert(s) => {
                self.need(30.0);
                let y = self.y;
                self.rule(LEFT, RIGHT, y, 1.2, RED);
                self.y += 4.0;
                self.lines(s, Style { face: Face::Bold, size: 11.0, colour: RED }, LEFT, WIDTH);
                let y = self.y + 1.0;
                self.rule(LEFT, RIGHT, y, 1.2, RED);
                self.y += 9.0;
            }
            Block::Title(s) => {
                self.lines(s, Style { face: Face::Bold, size: 19.0, colour: BLUE }, LEFT, WIDTH);
                self.y += 8.0;
            }
            Block::Heading(s) => self.heading(s, Style { face: Face::Bold, size: 13.0, colour: BLUE }, 12.0, 80.0, 1),
            Block::Subheading(s) => self.heading(s, Style { face: Face::Bold, size: 10.0, colour: INK }, 7.0, 50.0, 2),
            Block::Paragraph(s) => {
                self.lines(s, BODY, LEFT, WIDTH);
                self.y += 4.0;
            }
            Block::Strong(s) => {
                self.lines(s, Style { face: Face::Bold, size: 10.5, colour: GREEN }, LEFT, WIDTH);
                self.y += 4.0;
            }
            Block::Note(s) => {
                self.lines(s, NOTE, LEFT, WIDTH);
                self.y += 2.5;
            }
            Block::Facts(f) => self.facts(f),
            Block::Table(t) => self.table(t),
            Block::Figures(f) => self.figures(f)?,
            Block::PageBreak => {
                if !self.at_top() {
                    self.new_page();
                }
            }
        }
        Ok(())
    }
}

/// Draws on a page surface, setting the fill colour only when it changes.
struct Pen<'a> {
    fonts: [&'a Font; 3],
    current: Option<Colour>,
}

impl Pen<'_> {
    fn text(&mut self, s: &mut krilla::surface::Surface, x: f32, y: f32, st: Style, text: &str) {
        if self.current != Some(st.colour) {
            s.set_fill(Some(colour(st.colour)));
            self.current = Some(st.colour);
        }
        let f = match st.face {
            Face::Sans => self.fonts[0],
            Face::Bold => self.fonts[1],
            Face::Mono => self.fonts[2],
        };
        s.draw_text(Point::from_xy(x, y), f.clone(), st.size, text, false, TextDirection::Auto);
    }

    fn rule(&mut self, s: &mut krilla::surface::Surface, (x1, x2, y): (f32, f32, f32), width: f32, c: Colour) {
        let mut pb = PathBuilder::new();
        pb.move_to(x1, y);
        pb.line_to(x2, y);
        if let Some(path) = pb.finish() {
            s.set_fill(None);
            s.set_stroke(Some(Stroke { paint: rgb::Color::new(c.0, c.1, c.2).into(), width, ..Stroke::default() }));
            s.draw_path(&path);
            s.set_stroke(None);
            self.current = None;
        }
    }
}

fn colour(c: Colour) -> Fill {
    Fill { paint: rgb::Color::new(c.0, c.1, c.2).into(), opacity: NormalizedF32::ONE, rule: Default::default() }
}

/// Lays out and writes `doc` as PDF bytes.
pub(super) fn render(doc: &Document, creator: &str) -> Result<Vec<u8>> {
    let fonts = Fonts { sans: Metrics::new(SANS)?, bold: Metrics::new(SANS_BOLD)?, mono: Metrics::new(MONO)? };
    let mut l = Layout { fonts: &fonts, pages: vec![Vec::new()], y: TOP, images: Vec::new(), outline: Vec::new() };
    for b in &doc.blocks {
        l.block(b)?;
    }
    let font = |bytes: &'static [u8]| {
        Font::new(bytes.into(), 0).ok_or_else(|| Error::Internal("an embedded font cannot be read".into()))
    };
    let (sans, bold, mono) = (font(SANS)?, font(SANS_BOLD)?, font(MONO)?);
    let mut pdf = krilla::Document::new();
    let total = l.pages.len();
    let settings = PageSettings::from_wh(PAGE_W, PAGE_H).ok_or_else(|| Error::Internal("page size".into()))?;
    for (n, ops) in l.pages.iter().enumerate() {
        let mut page = pdf.start_page_with(settings.clone());
        let mut s = page.surface();
        let mut pen = Pen { fonts: [&sans, &bold, &mono], current: None };
        for op in ops {
            match op {
                Op::Text { x, y, style, text } => pen.text(&mut s, *x, *y, *style, text),
                Op::Image { x, y, w, h, image } => {
                    if let (Some(img), Some(size)) = (l.images.get(*image), Size::from_wh(*w, *h)) {
                        s.push_transform(&Transform::from_translate(*x, *y));
                        s.draw_image(img.clone(), size);
                        s.pop();
                    }
                }
                Op::Rule { x1, x2, y, width, colour: c } => pen.rule(&mut s, (*x1, *x2, *y), *width, *c),
            }
        }
        let fy = PAGE_H - 32.0;
        let footer = printable(&doc.footer);
        pen.text(&mut s, LEFT, fy, NOTE, &footer);
        let pn = format!("page {} of {total}", n + 1);
        let pw = fonts.width(NOTE.face, &pn, NOTE.size);
        pen.text(&mut s, RIGHT - pw, fy, NOTE, &pn);
        s.finish();
        page.finish();
    }
    let mut outline = Outline::new();
    let mut top: Option<OutlineNode> = None;
    for (level, text, page, y) in &l.outline {
        let node = OutlineNode::new(text.clone(), XyzDestination::new(*page, Point::from_xy(LEFT, *y)));
        if *level == 1 {
            if let Some(t) = top.take() {
                outline.push_child(t);
            }
            top = Some(node);
        } else if let Some(t) = top.as_mut() {
            t.push_child(node);
        } else {
            outline.push_child(node);
        }
    }
    if let Some(t) = top {
        outline.push_child(t);
    }
    pdf.set_outline(outline);
    pdf.set_metadata(Metadata::new().title(doc.title.clone()).creator(creator.to_string()));
    pdf.finish().map_err(|e| Error::Internal(format!("PDF writer: {e:?}")))
}
