//! What the report says, in order: the front page (case fields, the ledger's date, the tools,
//! the verification result), the evidence, the processing steps with their parameters, the
//! methods with references, the results (extracted frames beside their original,
//! measurements, every output with its hash and a sample of thumbnails), other records, how
//! to reproduce, and — for a large ledger — an appendix listing every file.
//!
//! Small ledgers list each output in the body; past [`DETAIL_LIMIT`] outputs the body gives a
//! summary per camera, recording and view and the appendix (and the CSV beside the report)
//! lists every file with its hash. Thumbnails are made for a sample: at most
//! [`THUMBS_PER_RECORDING`] per recording and [`MAX_THUMBS`] in all.

use super::case::{Case, CaseFields, Evidence, Input, Output, OutputKind};
use super::describe::{self, fmt, Methods};
use super::document::{printable, Block, Column, ColumnKind, Document, Fact, Figure, Table};
use super::thumbnail;
use super::verdict::Verdict;
use serde_json::Value;
use std::collections::{BTreeMap, HashMap};

/// Outputs listed one by one in the body; more go to the appendix.
pub(super) const DETAIL_LIMIT: usize = 150;
/// Thumbnails per recording (a sample spread over its outputs).
pub(super) const THUMBS_PER_RECORDING: usize = 6;
/// Thumbnails in the whole report.
pub(super) const MAX_THUMBS: usize = 48;

/// The ledger file's own identity.
#[derive(Debug, Clone)]
pub(super) struct LedgerFile {
    /// The path as given.
    pub(super) path: String,
    /// Its size in bytes.
    pub(super) size: u64,
    /// Its SHA-256.
    pub(super) sha256: String,
}

/// What the report is made from besides the case.
#[derive(Debug, Clone)]
pub(super) struct Context {
    /// The case's fields.
    pub(super) fields: CaseFields,
    /// The ledger file.
    pub(super) ledger: LedgerFile,
    /// The verification result.
    pub(super) verdict: Verdict,
    /// The program writing the report: name version (build …, target-os).
    pub(super) tool: String,
    /// The report's file name.
    pub(super) report: String,
    /// The per-file CSV written beside the report: its file name and SHA-256.
    pub(super) csv: (String, String),
    /// The trusted keys' fingerprints and the files they came from.
    pub(super) trusted: Vec<(String, String)>,
    /// The options to repeat the report: `--public-key` and `--root` arguments as given.
    pub(super) verify_args: String,
}

fn when(t: &str) -> String {
    // YYYY-MM-DDTHH:MM:SS.mmmZ, checked by the record parser.
    match (t.get(..10), t.get(11..23)) {
        (Some(d), Some(h)) => format!("{d} {h} UTC"),
        _ => printable(t),
    }
}

/// A whole number with thousands separated by commas.
fn thousands(n: u64) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

fn bytes_words(n: Option<u64>) -> String {
    n.map(|n| format!("{} bytes", thousands(n))).unwrap_or_else(|| "not recorded".into())
}

fn bytes_cell(n: Option<u64>) -> String {
    n.map(thousands).unwrap_or_default()
}

fn seconds(t: Option<f64>) -> String {
    t.map(|t| format!("{} s", fmt(t, 3))).unwrap_or_else(|| "time not recorded".into())
}

/// An output's frame in words: index, time.
fn frame_words(o: &Output) -> Option<String> {
    let f = o.frame?;
    Some(match o.frame_time {
        Some(t) => format!("frame {f} (index from 0) at {} s", fmt(t, 3)),
        None => format!("frame {f} (index from 0)"),
    })
}

/// A camera name for an input: the daemon's camera, else the command.
fn camera_of(c: &Case, i: Option<usize>) -> String {
    match i.and_then(|i| c.inputs.get(i)) {
        Some(inp) => match &inp.camera {
            Some(cam) => printable(cam),
            None => format!("({})", printable(&inp.command)),
        },
        None => "(no input recorded)".into(),
    }
}

/// One recorded file (or stream) with every input record of it and every output made from it.
struct Recording {
    inputs: Vec<usize>,
    outputs: Vec<usize>,
}

/// The inputs grouped by file (their SHA-256, or their path when none is recorded), in the
/// order the ledger first records each, with the outputs made from them; outputs without an
/// input come last.
fn recordings(c: &Case) -> Vec<Recording> {
    let mut out: Vec<Recording> = Vec::new();
    let mut by_file: HashMap<String, usize> = HashMap::new();
    let mut of_input: Vec<usize> = Vec::with_capacity(c.inputs.len());
    for (i, inp) in c.inputs.iter().enumerate() {
        let key = inp.sha256.clone().unwrap_or_else(|| format!("path:{}", inp.path));
        let g = *by_file.entry(key).or_insert_with(|| {
            out.push(Recording { inputs: Vec::new(), outputs: Vec::new() });
            out.len() - 1
        });
        if let Some(r) = out.get_mut(g) {
            r.inputs.push(i);
        }
        of_input.push(g);
    }
    let mut orphans = Recording { inputs: Vec::new(), outputs: Vec::new() };
    for (k, o) in c.outputs.iter().enumerate() {
        match o.input.and_then(|i| of_input.get(i)).and_then(|&g| out.get_mut(g)) {
            Some(r) => r.outputs.push(k),
            None => orphans.outputs.push(k),
        }
    }
    if !orphans.outputs.is_empty() {
        out.push(orphans);
    }
    out
}

/// Builds the report.
pub(super) fn document(c: &Case, ctx: &Context, evidence: &Evidence) -> Document {
    let title = ctx.fields.title.clone().map(|t| printable(&t)).unwrap_or_else(|| "Processing report".to_string());
    let mut footer = "flat360 report".to_string();
    if let Some(n) = &ctx.fields.case_number {
        footer.push_str(&format!(" · case {}", printable(n)));
    }
    footer.push_str(&format!(" · ledger SHA-256 {}…", ctx.ledger.sha256.get(..16).unwrap_or_default()));
    let mut d = Document { title: title.clone(), footer, blocks: Vec::new() };
    let b = &mut d.blocks;
    if !ctx.verdict.passed {
        b.push(Block::Alert(printable(&ctx.verdict.headline)));
    }
    b.push(Block::Title(title));
    front_page(b, c, ctx);
    summary(b, c);
    evidence_section(b, c);
    let methods = processing(b, c);
    methods_section(b, &methods);
    let mut thumbs = Thumbs { evidence, left: MAX_THUMBS };
    results(b, c, &mut thumbs);
    events(b, c);
    reproduce(b, c, ctx);
    if c.outputs.len() > DETAIL_LIMIT {
        appendix(b, c);
    }
    d
}

fn front_page(b: &mut Vec<Block>, c: &Case, ctx: &Context) {
    let f = &ctx.fields;
    let mut facts = Vec::new();
    if let Some(n) = &f.case_number {
        facts.push(Fact::plain("case number", printable(n)));
    }
    if let Some(e) = &f.examiner {
        facts.push(Fact::plain("examiner", printable(e)));
    }
    facts.push(Fact::plain(
        "date",
        match &c.last_time {
            Some(t) => {
                format!("{} (the ledger's last record; this report describes the ledger as it stood then)", when(t))
            }
            None => "the ledger holds no record".into(),
        },
    ));
    if let (Some(a), Some(z)) = (&c.first_time, &c.last_time) {
        facts.push(Fact::plain("records written", format!("from {} to {}", when(a), when(z))));
    }
    facts.push(Fact::plain("ledger", printable(&ctx.ledger.path)));
    facts.push(Fact::plain("ledger size", format!("{}, {} records", bytes_words(Some(ctx.ledger.size)), c.records)));
    facts.push(Fact::mono("ledger SHA-256", &ctx.ledger.sha256));
    let mut programs: BTreeMap<String, usize> = BTreeMap::new();
    for s in &c.sessions {
        *programs.entry(printable(&s.program.words())).or_default() += 1;
    }
    for (p, n) in &programs {
        facts.push(Fact::plain("written by", format!("{p}, {n} session{}", if *n == 1 { "" } else { "s" })));
    }
    facts.push(Fact::plain("report made by", ctx.tool.clone()));
    b.push(Block::Facts(facts));
    b.push(Block::Heading("Verification".into()));
    if ctx.verdict.passed {
        b.push(Block::Strong(ctx.verdict.headline.clone()));
    } else {
        b.push(Block::Alert(printable(&ctx.verdict.headline)));
    }
    for s in &ctx.verdict.established {
        b.push(Block::Paragraph(printable(s)));
    }
    if let Some(why) = &c.unread {
        b.push(Block::Alert(format!("Reading the ledger for this report stopped early: {}", printable(why))));
    }
    if let Some((seq, line)) = &c.last_checkpoint {
        let root = line.split("\"root\":\"").nth(1).and_then(|r| r.get(..64)).unwrap_or_default();
        let hash = line.split("\"hash\":\"").nth(1).and_then(|r| r.get(..64)).unwrap_or_default();
        b.push(Block::Facts(vec![
            Fact::plain("last checkpoint", format!("record {seq}, covering records 0 to {}", seq.saturating_sub(1))),
            Fact::mono("its tree head", printable(root)),
            Fact::mono("its record hash", printable(hash)),
        ]));
    }
    b.push(Block::Subheading("Not checked".into()));
    for s in &ctx.verdict.not_checked {
        b.push(Block::Paragraph(printable(s)));
    }
}

/// Recordings per camera with their outputs per view.
fn summary(b: &mut Vec<Block>, c: &Case) {
    b.push(Block::Heading("Summary".into()));
    let views = c.outputs.iter().filter(|o| o.kind == OutputKind::View).count();
    b.push(Block::Paragraph(format!(
        "The ledger records {} input{}, {} output file{} ({} flattened view{}), {} extracted frame{}, {} measurement{} \
         and {} writer session{}.",
        c.inputs.len(),
        if c.inputs.len() == 1 { "" } else { "s" },
        c.outputs.len(),
        if c.outputs.len() == 1 { "" } else { "s" },
        views,
        if views == 1 { "" } else { "s" },
        c.extractions.len(),
        if c.extractions.len() == 1 { "" } else { "s" },
        c.measurements.len(),
        if c.measurements.len() == 1 { "" } else { "s" },
        c.sessions.len(),
        if c.sessions.len() == 1 { "" } else { "s" },
    )));
    let sessions = c
        .sessions
        .iter()
        .enumerate()
        .map(|(n, s)| {
            vec![
                (n + 1).to_string(),
                s.seq.to_string(),
                when(&s.time),
                printable(&s.program.words()),
                s.key_fingerprint
                    .as_ref()
                    .map_or("unsigned".into(), |k| format!("key {}…", k.get(..16).unwrap_or_default())),
                if s.clean { "yes".into() } else { "no".into() },
            ]
        })
        .collect::<Vec<_>>();
    if !sessions.is_empty() {
        b.push(Block::Table(Table {
            columns: vec![
                Column { title: "session".into(), kind: ColumnKind::Number(7) },
                Column { title: "record".into(), kind: ColumnKind::Number(7) },
                Column { title: "started".into(), kind: ColumnKind::Words(1.3) },
                Column { title: "program".into(), kind: ColumnKind::Words(2.0) },
                Column { title: "signed by".into(), kind: ColumnKind::Words(1.3) },
                Column { title: "clean stop".into(), kind: ColumnKind::Words(0.7) },
            ],
            rows: sessions,
        }));
    }
    let mut rows = Vec::new();
    for r in recordings(c) {
        let mut per_view: BTreeMap<String, usize> = BTreeMap::new();
        for o in r.outputs.iter().filter_map(|&k| c.outputs.get(k)) {
            *per_view.entry(printable(&o.view)).or_default() += 1;
        }
        let inputs: Vec<&Input> = r.inputs.iter().filter_map(|&i| c.inputs.get(i)).collect();
        let frames: u64 = inputs
            .iter()
            .map(|inp| inp.spans.iter().map(|s| s.count).sum::<u64>().max(inp.frames.len() as u64))
            .max()
            .unwrap_or(0);
        let outs: Vec<String> = per_view.iter().map(|(v, n)| format!("{v} {n}")).collect();
        rows.push(vec![
            r.inputs.first().map_or_else(String::new, |&i| camera_of(c, Some(i))),
            inputs.first().map_or_else(String::new, |i| printable(&i.path)),
            if frames == 0 { "—".into() } else { frames.to_string() },
            if outs.is_empty() { "none".into() } else { outs.join(", ") },
        ]);
    }
    if !rows.is_empty() {
        b.push(Block::Table(Table {
            columns: vec![
                Column { title: "camera".into(), kind: ColumnKind::Words(1.0) },
                Column { title: "recording".into(), kind: ColumnKind::Words(2.2) },
                Column { title: "frames".into(), kind: ColumnKind::Number(7) },
                Column { title: "outputs per view".into(), kind: ColumnKind::Words(2.2) },
            ],
            rows,
        }));
    }
}

fn input_facts(inp: &Input) -> Vec<Fact> {
    let mut f = vec![Fact::plain(if inp.stream { "stream" } else { "path" }, printable(&inp.path))];
    if !inp.stream {
        f.push(Fact::plain("size", bytes_words(inp.size)));
        f.push(Fact::mono("SHA-256", inp.sha256.clone().unwrap_or_else(|| "not recorded".into())));
    }
    f.push(Fact::plain(
        "recorded",
        format!(
            "record {} at {}, read by {}{}",
            inp.seq,
            when(&inp.time),
            printable(&inp.command),
            inp.camera.as_ref().map(|c| format!(" for camera {}", printable(c))).unwrap_or_default()
        ),
    ));
    for s in &inp.spans {
        f.push(Fact::plain(
            "frames",
            format!(
                "{} frame{} from index {} ({}) to {} ({}){}, {} × {} px {}",
                s.count,
                if s.count == 1 { "" } else { "s" },
                s.first,
                seconds(s.first_time),
                s.last,
                seconds(s.last_time),
                if s.count < (s.last - s.first.min(s.last)).saturating_add(1) {
                    "; some frames of the live source were dropped"
                } else {
                    ""
                },
                s.width.map_or("?".into(), |w| w.to_string()),
                s.height.map_or("?".into(), |h| h.to_string()),
                printable(&s.pixel_format),
            ),
        ));
        f.push(Fact::mono("frames Merkle root", printable(&s.merkle_root)));
        f.push(Fact::plain("frame hashes", format!("{} (record {})", printable(&s.sidecar), s.seq)));
    }
    for fr in &inp.frames {
        f.push(Fact::plain(
            "decoded frame",
            format!(
                "index {}{}, {} × {} px {} (record {})",
                fr.index,
                match (fr.time, fr.pts, &fr.time_base) {
                    (Some(t), Some(p), Some(tb)) => format!(" at {} s (pts {p} × {} s)", fmt(t, 3), printable(tb)),
                    (Some(t), _, _) => format!(" at {} s", fmt(t, 3)),
                    _ => String::new(),
                },
                fr.width.map_or("?".into(), |w| w.to_string()),
                fr.height.map_or("?".into(), |h| h.to_string()),
                printable(&fr.pixel_format),
                fr.seq
            ),
        ));
        f.push(Fact::mono("its pixels' SHA-256", printable(&fr.sha256)));
    }
    f
}

fn evidence_section(b: &mut Vec<Block>, c: &Case) {
    b.push(Block::Heading("Evidence".into()));
    if c.inputs.is_empty() {
        b.push(Block::Paragraph("The ledger records no input.".into()));
        return;
    }
    b.push(Block::Paragraph(
        "Every input the ledger records, in order, with its size and SHA-256 as read before processing, and the frames \
         decoded from it."
            .into(),
    ));
    if c.inputs.len() <= 40 {
        for (i, inp) in c.inputs.iter().enumerate() {
            b.push(Block::Subheading(format!("Input {}", i + 1)));
            b.push(Block::Facts(input_facts(inp)));
        }
    } else {
        let rows = c
            .inputs
            .iter()
            .map(|i| {
                let frames = match (i.spans.first(), i.spans.last()) {
                    (Some(a), Some(z)) => format!("{}–{}", a.first, z.last),
                    _ => i.frames.first().map(|f| f.index.to_string()).unwrap_or_default(),
                };
                vec![
                    i.seq.to_string(),
                    printable(&i.path),
                    frames,
                    bytes_cell(i.size),
                    i.sha256.clone().unwrap_or_default(),
                ]
            })
            .collect();
        b.push(Block::Table(Table {
            columns: vec![
                Column { title: "record".into(), kind: ColumnKind::Number(7) },
                Column { title: "input".into(), kind: ColumnKind::Words(1.0) },
                Column { title: "frames".into(), kind: ColumnKind::Number(11) },
                Column { title: "bytes".into(), kind: ColumnKind::Number(13) },
                Column { title: "SHA-256".into(), kind: ColumnKind::Hash },
            ],
            rows,
        }));
    }
}

/// One processing step: a view of a camera model, with the outputs it made.
struct Step {
    camera: usize,
    output: usize,
    outputs: Vec<usize>,
}

fn step_key(o: &Output) -> String {
    format!(
        "{}|{}|{}",
        o.plan.as_ref().map(Value::to_string).unwrap_or_default(),
        o.lut_sha256.as_deref().unwrap_or_default(),
        o.chroma_lut_sha256.as_deref().unwrap_or_default()
    )
}

fn processing(b: &mut Vec<Block>, c: &Case) -> Methods {
    let mut m = Methods { measurement: !c.measurements.is_empty(), ..Methods::default() };
    b.push(Block::Heading("Processing, in order".into()));
    b.push(Block::Paragraph(
        "Each distinct camera model and view, in the order the ledger first records it, with its parameters: \
         angles in degrees, sizes in pixels. Resolved values are those flat360 computed and recorded; values \"as \
         given\" are the parameters the examiner or the configuration supplied."
            .into(),
    ));
    let mut cameras: Vec<(String, usize)> = Vec::new();
    let mut steps: Vec<Step> = Vec::new();
    let mut by_key: HashMap<String, usize> = HashMap::new();
    for (k, o) in c.outputs.iter().enumerate() {
        let (Some(cam), Some(_)) = (&o.camera, &o.plan) else { continue };
        let ck = cam.to_string();
        let cam_no = match cameras.iter().position(|(x, _)| *x == ck) {
            Some(n) => n,
            None => {
                cameras.push((ck, k));
                cameras.len() - 1
            }
        };
        let key = format!("{cam_no}|{}", step_key(o));
        match by_key.get(&key) {
            Some(&s) => {
                if let Some(st) = steps.get_mut(s) {
                    st.outputs.push(k);
                }
            }
            None => {
                by_key.insert(key, steps.len());
                steps.push(Step { camera: cam_no, output: k, outputs: vec![k] });
            }
        }
    }
    if steps.is_empty() {
        b.push(Block::Paragraph("The ledger records no flattened view.".into()));
    }
    let mut shown = vec![false; cameras.len()];
    for (n, st) in steps.iter().enumerate() {
        let Some(o) = c.outputs.get(st.output) else { continue };
        if let (Some(cam), Some(false)) = (&o.camera, shown.get(st.camera).copied()) {
            if let Some(s) = shown.get_mut(st.camera) {
                *s = true;
            }
            let given = o.recipe.as_ref().and_then(|r| r.get("camera"));
            b.push(Block::Subheading(format!("Camera model {} — {}", st.camera + 1, camera_of(c, o.input))));
            b.push(Block::Facts(describe::camera_facts(cam, given)));
            if let Some(k) = cam.get("projection").and_then(Value::as_object).and_then(|p| p.keys().next()) {
                m.projections.insert(k.clone());
            }
        }
        let Some(plan) = &o.plan else { continue };
        let name = plan.get("name").and_then(Value::as_str).unwrap_or("?");
        b.push(Block::Subheading(format!(
            "Step {}: view \"{}\" of camera model {}",
            n + 1,
            printable(name),
            st.camera + 1
        )));
        let given = o.recipe.as_ref().and_then(|r| r.get("view"));
        let mut facts = describe::view_facts(plan, given, o.lut_sha256.as_deref(), o.chroma_lut_sha256.as_deref());
        let first = st.outputs.first().and_then(|&k| c.outputs.get(k)).map_or(0, |o| o.seq);
        let last = st.outputs.last().and_then(|&k| c.outputs.get(k)).map_or(0, |o| o.seq);
        facts.push(Fact::plain(
            "applied",
            format!(
                "{} output{} (records {first} to {last}){}",
                st.outputs.len(),
                if st.outputs.len() == 1 { "" } else { "s" },
                o.recipe
                    .as_ref()
                    .and_then(|r| r.get("op"))
                    .and_then(Value::as_str)
                    .map(|op| format!(", recipe {}", printable(op)))
                    .unwrap_or_default()
            ),
        ));
        b.push(Block::Facts(facts));
        let t = |k: &str| plan.get(k).and_then(Value::as_str).unwrap_or_default().to_string();
        m.views.insert(t("kind"));
        m.kernels.insert(t("interp"));
        m.antialias |= t("antialias") == "auto";
        m.video |= o.chroma_lut_sha256.is_some();
    }
    m
}

fn methods_section(b: &mut Vec<Block>, m: &Methods) {
    b.push(Block::Heading("Methods".into()));
    for (head, words) in describe::method_paragraphs(m) {
        b.push(Block::Subheading(head));
        b.push(Block::Paragraph(words));
    }
    b.push(Block::Subheading("References".into()));
    for r in describe::REFERENCES {
        b.push(Block::Note((*r).to_string()));
    }
}

struct Thumbs<'a> {
    evidence: &'a Evidence,
    left: usize,
}

impl Thumbs<'_> {
    fn take(&mut self, o: &Output, caption: Vec<String>) -> Option<Figure> {
        if self.left == 0 {
            return None;
        }
        let f = thumbnail::of_output(o, self.evidence, caption).ok()?;
        self.left -= 1;
        Some(f)
    }
}

fn file_facts(o: &Output) -> Vec<Fact> {
    let mut f = vec![
        Fact::plain("file", printable(&o.path)),
        Fact::plain(
            "recorded",
            format!(
                "record {} at {}, view \"{}\"{}",
                o.seq,
                when(&o.time),
                printable(&o.view),
                o.same_as.map(|s| format!(", the same file as record {s}")).unwrap_or_default()
            ),
        ),
        Fact::plain("size", bytes_words(o.size)),
        Fact::mono("SHA-256", printable(&o.sha256)),
    ];
    if let Some(w) = frame_words(o) {
        f.push(Fact::plain("from", w));
    }
    if let Some(s) = &o.frame_sha256 {
        f.push(Fact::mono("frame pixels' SHA-256", printable(s)));
    }
    f
}

fn caption(o: &Output) -> Vec<String> {
    let mut c = vec![format!("{} · record {}", printable(&o.view), o.seq)];
    if let Some(f) = o.frame {
        c.push(format!("frame {f}{}", o.frame_time.map(|t| format!(" at {} s", fmt(t, 3))).unwrap_or_default()));
    } else if o.is_video() {
        c.push("first frame of the video".into());
    }
    c
}

/// Indices spread evenly over `n` items, at most `k` of them.
fn sample(n: usize, k: usize) -> Vec<usize> {
    if n <= k {
        return (0..n).collect();
    }
    (0..k).map(|i| i * (n - 1) / (k - 1).max(1)).collect()
}

fn results(b: &mut Vec<Block>, c: &Case, thumbs: &mut Thumbs) {
    b.push(Block::PageBreak);
    b.push(Block::Heading("Results".into()));
    if !c.extractions.is_empty() {
        b.push(Block::Subheading("Extracted frames".into()));
        for e in &c.extractions {
            let inp = e.input.and_then(|i| c.inputs.get(i));
            let frame = inp.and_then(|i| i.frames.iter().rev().find(|f| Some(f.index) == e.frame));
            let mut facts = vec![
                Fact::plain(
                    "extraction",
                    format!("record {}: camera \"{}\", asked for {}", e.seq, printable(&e.camera), printable(&e.at)),
                ),
                Fact::plain("recording", inp.map_or("not recorded".into(), |i| printable(&i.path))),
            ];
            if let Some(f) = frame {
                facts.push(Fact::plain(
                    "frame",
                    format!("index {}{}", f.index, f.time.map(|t| format!(" at {} s", fmt(t, 3))).unwrap_or_default()),
                ));
                facts.push(Fact::mono("frame pixels' SHA-256", printable(&f.sha256)));
            }
            b.push(Block::Facts(facts));
            let files: Vec<usize> = e.original.into_iter().chain(e.views.iter().copied()).collect();
            let figs: Vec<Figure> = files
                .iter()
                .filter_map(|&k| c.outputs.get(k))
                .filter_map(|o| {
                    let mut cap = caption(o);
                    if o.kind == OutputKind::Original {
                        cap.insert(0, "original, untouched".into());
                    }
                    thumbs.take(o, cap)
                })
                .collect();
            if !figs.is_empty() {
                b.push(Block::Figures(figs));
            }
            for o in files.iter().filter_map(|&k| c.outputs.get(k)) {
                b.push(Block::Facts(file_facts(o)));
            }
        }
    }
    if !c.measurements.is_empty() {
        b.push(Block::Subheading("Measurements".into()));
        for (n, m) in c.measurements.iter().enumerate() {
            b.push(Block::Paragraph(format!("Measurement {} (record {}) on {}.", n + 1, m.seq, printable(&m.image))));
            if let Some(o) = m.annotation.and_then(|k| c.outputs.get(k)) {
                let cap = vec![format!("the clicks drawn · record {}", o.seq)];
                if let Some(f) = thumbs.take(o, cap) {
                    b.push(Block::Figures(vec![f]));
                }
            }
            b.push(Block::Facts(describe::measurement_facts(&m.body)));
            if let Some(i) = m.input.and_then(|i| c.inputs.get(i)) {
                b.push(Block::Facts(vec![Fact::mono("image SHA-256", i.sha256.clone().unwrap_or_default())]));
            }
            if let Some(o) = m.annotation.and_then(|k| c.outputs.get(k)) {
                b.push(Block::Facts(file_facts(o)));
            }
        }
    }
    b.push(Block::Subheading("Outputs".into()));
    let shown: std::collections::HashSet<usize> =
        c.extractions.iter().flat_map(|e| e.original.into_iter().chain(e.views.iter().copied())).collect();
    let groups: Vec<Recording> = recordings(c)
        .into_iter()
        .map(|mut r| {
            r.outputs.retain(|k| {
                !shown.contains(k)
                    && c.outputs.get(*k).is_some_and(|o| matches!(o.kind, OutputKind::View | OutputKind::FrameHashes))
            });
            r
        })
        .filter(|r| !r.outputs.is_empty())
        .collect();
    if groups.is_empty() {
        b.push(Block::Paragraph("No other flattened view or frames record.".into()));
    }
    let detail = c.outputs.len() <= DETAIL_LIMIT;
    if !detail {
        b.push(Block::Paragraph(format!(
            "The ledger records {} outputs: they are summarised here per recording and view, with thumbnails of a \
             sample; Appendix A lists every file with its size and SHA-256, and the CSV file beside this report \
             lists each with its frame and parameters' hashes.",
            c.outputs.len()
        )));
    }
    for r in &groups {
        let ks = &r.outputs;
        let inp = r.inputs.first().and_then(|&i| c.inputs.get(i));
        let from = match inp {
            Some(i) => match &i.camera {
                Some(cam) => format!("From {}, camera {}", printable(&i.path), printable(cam)),
                None => format!("From {} (read by {})", printable(&i.path), printable(&i.command)),
            },
            None => "Without a recorded input".to_string(),
        };
        b.push(Block::Paragraph(format!("{from}: {} file{}.", ks.len(), if ks.len() == 1 { "" } else { "s" })));
        let pictures: Vec<usize> =
            ks.iter().copied().filter(|&k| c.outputs.get(k).is_some_and(|o| o.is_still() || o.is_video())).collect();
        let figs: Vec<Figure> = sample(pictures.len(), THUMBS_PER_RECORDING)
            .into_iter()
            .filter_map(|i| pictures.get(i).and_then(|&k| c.outputs.get(k)))
            .filter_map(|o| thumbs.take(o, caption(o)))
            .collect();
        if !figs.is_empty() {
            b.push(Block::Figures(figs));
        }
        if detail {
            for o in ks.iter().filter_map(|&k| c.outputs.get(k)) {
                b.push(Block::Facts(file_facts(o)));
            }
        } else {
            let mut per_view: BTreeMap<String, (usize, Option<u64>, Option<u64>)> = BTreeMap::new();
            for o in ks.iter().filter_map(|&k| c.outputs.get(k)) {
                let e = per_view.entry(printable(&o.view)).or_insert((0, None, None));
                e.0 += 1;
                if let Some(f) = o.frame {
                    e.1 = Some(e.1.map_or(f, |x: u64| x.min(f)));
                    e.2 = Some(e.2.map_or(f, |x: u64| x.max(f)));
                }
            }
            let rows = per_view
                .into_iter()
                .map(|(v, (n, a, z))| {
                    vec![
                        v,
                        n.to_string(),
                        match (a, z) {
                            (Some(a), Some(z)) => format!("{a}–{z}"),
                            _ => "—".into(),
                        },
                    ]
                })
                .collect();
            b.push(Block::Table(Table {
                columns: vec![
                    Column { title: "view".into(), kind: ColumnKind::Words(1.0) },
                    Column { title: "files".into(), kind: ColumnKind::Number(9) },
                    Column { title: "frames".into(), kind: ColumnKind::Number(17) },
                ],
                rows,
            }));
        }
    }
}

fn events(b: &mut Vec<Block>, c: &Case) {
    if c.events.is_empty() {
        return;
    }
    b.push(Block::Heading("Other records".into()));
    b.push(Block::Paragraph(
        "Records that tell of errors, recoveries after an unclean end, deleted outputs, key changes and the daemon's \
         streams, in order."
            .into(),
    ));
    let rows = c
        .events
        .iter()
        .map(|e| vec![e.seq.to_string(), when(&e.time), e.kind.to_string(), printable(&e.words)])
        .collect();
    b.push(Block::Table(Table {
        columns: vec![
            Column { title: "record".into(), kind: ColumnKind::Number(7) },
            Column { title: "time".into(), kind: ColumnKind::Words(1.0) },
            Column { title: "kind".into(), kind: ColumnKind::Words(0.7) },
            Column { title: "what it says".into(), kind: ColumnKind::Words(3.0) },
        ],
        rows,
    }));
}

fn reproduce(b: &mut Vec<Block>, c: &Case, ctx: &Context) {
    b.push(Block::Heading("How to reproduce".into()));
    let ledger = printable(&ctx.ledger.path);
    let keys = if ctx.trusted.is_empty() {
        " --public-key KEY.pub".to_string()
    } else {
        ctx.trusted.iter().map(|(_, f)| format!(" --public-key {}", printable(f))).collect()
    };
    b.push(Block::Paragraph(
        "Anyone with the ledger, the files it names and flat360 can check every statement of this report. With the \
         examiner's public key (obtained independently of the ledger), `verify` checks the chain, every checkpoint \
         and signature and every file's size and SHA-256, and with --reproduce re-creates every output from its \
         recorded input and parameters and compares it byte for byte:"
            .into(),
    ));
    b.push(Block::Facts(vec![Fact::mono("flat360", format!("flat360 verify {ledger}{keys} --reproduce"))]));
    b.push(Block::Paragraph(
        "The independent verifier, written from the published format (docs/ledger.md) with Python's standard library \
         and the cryptography package, checks the same without flat360's code:"
            .into(),
    ));
    b.push(Block::Facts(vec![Fact::mono("Python", format!("python3 scripts/verify_ledger.py {ledger}{keys}"))]));
    let mut facts = Vec::new();
    for (fp, file) in &ctx.trusted {
        facts.push(Fact::mono("trusted key fingerprint", fp.clone()));
        facts.push(Fact::plain("from", printable(file)));
    }
    let mut announced: Vec<&String> = c.sessions.iter().filter_map(|s| s.key_fingerprint.as_ref()).collect();
    announced.dedup();
    for fp in announced {
        facts.push(Fact::mono("key the ledger announces", printable(fp)));
    }
    if facts.is_empty() {
        facts.push(Fact::plain("keys", "no key was given and the ledger announces none: its checkpoints are unsigned"));
    }
    b.push(Block::Facts(facts));
    b.push(Block::Paragraph(
        "A single record (an output, a measurement) can be shown without disclosing the others by an inclusion proof, \
         and a single video frame's hash by a frame proof; both are checked with `flat360 ledger check-proof`:"
            .into(),
    ));
    b.push(Block::Facts(vec![
        Fact::mono("record proof", format!("flat360 ledger prove {ledger} --record N")),
        Fact::mono("frame proof", format!("flat360 ledger prove {ledger} --input RECORDING --frame N")),
    ]));
    b.push(Block::Paragraph(format!(
        "This report is itself reproducible: the same command on the same ledger and files gives the same bytes. \
         Beside it, {} lists every input and output with its record, size, SHA-256, view, frame and table hash.",
        printable(&ctx.csv.0)
    )));
    b.push(Block::Facts(vec![
        Fact::mono("report", format!("flat360 report {ledger}{} -o {}", ctx.verify_args, printable(&ctx.report))),
        Fact::mono("CSV SHA-256", ctx.csv.1.clone()),
    ]));
}

fn appendix(b: &mut Vec<Block>, c: &Case) {
    b.push(Block::PageBreak);
    b.push(Block::Heading("Appendix A: every file".into()));
    b.push(Block::Paragraph(
        "Every input and output the ledger records, in record order, with its size and SHA-256.".into(),
    ));
    let mut rows: Vec<(u64, Vec<String>)> = c
        .inputs
        .iter()
        .map(|i| {
            (
                i.seq,
                vec![i.seq.to_string(), printable(&i.path), bytes_cell(i.size), i.sha256.clone().unwrap_or_default()],
            )
        })
        .collect();
    rows.extend(
        c.outputs
            .iter()
            .map(|o| (o.seq, vec![o.seq.to_string(), printable(&o.path), bytes_cell(o.size), printable(&o.sha256)])),
    );
    rows.sort_by_key(|r| r.0);
    b.push(Block::Table(Table {
        columns: vec![
            Column { title: "record".into(), kind: ColumnKind::Number(7) },
            Column { title: "file".into(), kind: ColumnKind::Words(1.0) },
            Column { title: "bytes".into(), kind: ColumnKind::Number(13) },
            Column { title: "SHA-256".into(), kind: ColumnKind::Hash },
        ],
        rows: rows.into_iter().map(|r| r.1).collect(),
    }));
}
