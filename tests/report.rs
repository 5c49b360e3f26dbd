//! `flat360 report` (issue 15): a report a court can read, made from a real ledger written by
//! the real commands (`flatten` of stills and of a video, `extract`, `measure`) on synthetic
//! pictures. The PDF is read back with poppler's tools (Debian `poppler-utils`, installed by
//! scripts/install-deps.sh): every input and output SHA-256 is in its text, unbroken; its
//! pages render; its thumbnails are there. A tampered ledger's report says so on its first
//! line, in red, and `--strict` refuses. The same ledger gives the same bytes twice. The HTML
//! is one self-contained file and escapes every piece of ledger text.

mod common;

use common::{run, run_ok, tempdir};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn tool(name: &str, args: &[&str]) -> Output {
    let o = Command::new(name).args(args).output().unwrap_or_else(|e| panic!("{name} (poppler-utils): {e}"));
    assert!(o.status.success(), "{name} {args:?}: {}", stderr(&o));
    o
}

fn pdftotext(pdf: &Path) -> String {
    String::from_utf8(tool("pdftotext", &[s(pdf), "-"]).stdout).expect("UTF-8 text")
}

/// Every input's and output's SHA-256 in the ledger, and every frame's pixel SHA-256.
fn file_hashes(ledger: &Path) -> Vec<String> {
    let mut out = Vec::new();
    for line in std::fs::read_to_string(ledger).unwrap().lines() {
        let r: serde_json::Value = serde_json::from_str(line).unwrap();
        if r["kind"] == "input" || r["kind"] == "output" {
            if let Some(h) = r["body"]["sha256"].as_str() {
                out.push(h.to_string());
            }
        }
    }
    out
}

struct Case {
    _dir: tempfile::TempDir,
    root: PathBuf,
    ledger: PathBuf,
    pubkey: PathBuf,
}

fn ffmpeg_clip(eq: &Path, out: &Path) {
    let st = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-loop", "1", "-framerate", "30", "-i", s(eq)])
        .args(["-vf", "scroll=horizontal=0.01,format=yuv420p", "-frames:v", "12", "-c:v", "libx264", "-g", "6"])
        .arg(out)
        .status()
        .expect("ffmpeg");
    assert!(st.success());
}

/// A case folder: a fisheye still flattened twice, a video flattened to stills (with its
/// frames sidecar), one frame extracted with its original, and a measurement with its
/// annotated picture; every session signed.
fn case() -> Case {
    let dir = tempdir();
    let root = dir.path().join("case");
    std::fs::create_dir_all(root.join("evidence")).unwrap();
    std::fs::create_dir_all(root.join("out")).unwrap();
    let key = root.join("examiner.key");
    run_ok(&["keygen", s(&key)]);
    let pubkey = root.join("examiner.key.pub");
    let ledger = root.join("ledger.jsonl");
    let fish = root.join("evidence/ceiling.png");
    run_ok(&[
        "synth",
        "-o",
        s(&fish),
        "--projection",
        "fisheye",
        "--lens",
        "equidistant",
        "--fov",
        "180",
        "--size",
        "320x320",
        "--camera-height",
        "280",
        "--supersample",
        "1",
    ]);
    for (name, az) in [("door", "30"), ("desk", "-120")] {
        let out = root.join(format!("out/{name}.png"));
        run_ok(&[
            "flatten",
            s(&fish),
            "-o",
            s(&out),
            "--projection",
            "fisheye",
            "--azimuth",
            az,
            "--elevation",
            "-25",
            "--hfov",
            "80",
            "--size",
            "200x120",
            "--ledger",
            s(&ledger),
            "--signing-key",
            s(&key),
        ]);
    }
    let eq = root.join("evidence/room.png");
    run_ok(&["synth", "-o", s(&eq), "--size", "320x160", "--supersample", "1"]);
    let video = root.join("evidence/clip.mp4");
    ffmpeg_clip(&eq, &video);
    run_ok(&[
        "flatten",
        s(&video),
        "-o",
        s(&root.join("out/v_%03d.png")),
        "--size",
        "96x64",
        "--every",
        "4",
        "-q",
        "--ledger",
        s(&ledger),
        "--signing-key",
        s(&key),
    ]);
    let cfg = root.join("cameras.toml");
    std::fs::write(
        &cfg,
        format!(
            "[daemon]\nledger = \"{}\"\nsigning_key = \"{}\"\n[[camera]]\nname = \"room\"\n[[camera.view]]\nname = \"front\"\nazimuth = 20.0\nelevation = -10.0\nsize = [160, 96]\n[[camera.view]]\nname = \"back\"\nazimuth = 200.0\nsize = [160, 96]\n",
            ledger.display(),
            key.display()
        ),
    )
    .unwrap();
    run_ok(&[
        "extract",
        s(&video),
        "--at",
        "frame:5",
        "--config",
        s(&cfg),
        "--camera",
        "room",
        "--out",
        s(&root.join("out/extract")),
    ]);
    run_ok(&[
        "measure",
        s(&eq),
        "--feet",
        "170.5,120.5",
        "--head",
        "170.5,60.5",
        "--camera-height",
        "150",
        "--annotate",
        s(&root.join("out/measured.png")),
        "--ledger",
        s(&ledger),
        "--signing-key",
        s(&key),
    ]);
    run_ok(&["verify", s(&ledger), "--public-key", s(&pubkey)]);
    Case { _dir: dir, root, ledger, pubkey }
}

fn report(c: &Case, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "report",
        s(&c.ledger),
        "-o",
        s(out),
        "--public-key",
        s(&c.pubkey),
        "--title",
        "Lobby incident, 3 March",
        "--examiner",
        "A. Examiner",
        "--case-number",
        "2026-0042",
    ];
    args.extend_from_slice(extra);
    run(&args)
}

#[test]
fn a_report_lists_every_hash_renders_shows_thumbnails_and_is_reproducible() {
    let c = case();
    let pdf = c.root.join("report.pdf");
    let o = report(&c, &pdf, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = pdftotext(&pdf);

    // Every input and output SHA-256 of the ledger, each unbroken on one line.
    let hashes = file_hashes(&c.ledger);
    assert!(hashes.len() >= 14, "{} hashes", hashes.len());
    for h in &hashes {
        assert!(text.lines().any(|l| l.contains(h.as_str())), "SHA-256 {h} not in the PDF's text");
    }
    // The front page: case fields, the ledger's date, the tool, the verification in words.
    let first: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).take(3).collect();
    assert_eq!(first.first().copied(), Some("Lobby incident, 3 March"), "{first:?}");
    for want in [
        "2026-0042",
        "A. Examiner",
        "Verification passed: integrity and authenticity",
        "flat360 0.1.0 (build",
        "Not checked",
        "Processing, in order",
        "Keys a = −0.5",
        "References",
        "How to reproduce",
        "scripts/verify_ledger.py",
        "--reproduce",
        "Extracted frames",
        "original, untouched",
        "Measurements",
        "it does not cover",
        "camera height",
    ] {
        assert!(text.contains(want), "{want:?} not in the report");
    }
    let fingerprint = {
        let k = flat360::provenance::keys::read_verifying(&c.pubkey).unwrap();
        flat360::provenance::keys::fingerprint(&k)
    };
    assert!(text.contains(&fingerprint), "the trusted key's fingerprint is not in the report");
    // The date is the ledger's: its last record's time, not the time of the report.
    let last: serde_json::Value =
        serde_json::from_str(std::fs::read_to_string(&c.ledger).unwrap().lines().last().unwrap()).unwrap();
    let t = last["time"].as_str().unwrap();
    assert!(text.contains(&format!("{} {} UTC", &t[..10], &t[11..23])), "the ledger's date {t}");
    // The views' parameters in words and units.
    assert!(text.contains("centre at azimuth 30°, elevation −25°"), "door view's direction");
    assert!(text.contains("80° horizontally"), "door view's field of view");
    assert!(text.contains("200 × 120 px"), "door view's size");

    // Pages render.
    let info = String::from_utf8(tool("pdfinfo", &[s(&pdf)]).stdout).unwrap();
    let pages: usize =
        info.lines().find_map(|l| l.strip_prefix("Pages:")).map(|n| n.trim().parse().unwrap()).expect("page count");
    assert!(pages >= 4, "{pages} pages");
    let png = c.root.join("pages");
    std::fs::create_dir_all(&png).unwrap();
    tool("pdftoppm", &["-r", "30", "-png", s(&pdf), s(&png.join("p"))]);
    let rendered: Vec<PathBuf> = std::fs::read_dir(&png).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(rendered.len(), pages);
    for p in &rendered {
        let img = common::read(p);
        assert!(img.width > 100 && img.height > 100, "{}", p.display());
    }

    // Thumbnails: the two still views, a sample of the video's, the extracted original and its
    // two views, the measurement's picture — JPEGs at most 240 pixels wide.
    let list = String::from_utf8(tool("pdfimages", &["-list", s(&pdf)]).stdout).unwrap();
    let images: Vec<Vec<&str>> =
        list.lines().skip(2).map(|l| l.split_whitespace().collect::<Vec<_>>()).filter(|f| f.len() > 5).collect();
    assert!(images.len() >= 9, "{} images:\n{list}", images.len());
    for f in &images {
        let (w, h): (u32, u32) = (f[3].parse().unwrap(), f[4].parse().unwrap());
        assert!(w <= 240 && h <= 180 && w > 10, "{f:?}");
        assert_eq!(f[2], "image", "{f:?}");
        assert_eq!(f[8], "jpeg", "{f:?}");
    }

    // The CSV beside it lists every file.
    let csv = std::fs::read_to_string(c.root.join("report.csv")).unwrap();
    for h in &hashes {
        assert!(csv.contains(h.as_str()), "{h} not in the CSV");
    }
    assert_eq!(csv.lines().count(), hashes.len() + 1);

    // The same ledger gives the same bytes: PDF, CSV and HTML, made twice under one name.
    let first_pdf = std::fs::read(&pdf).unwrap();
    std::fs::remove_file(&pdf).unwrap();
    assert!(report(&c, &pdf, &[]).status.success());
    assert!(std::fs::read(&pdf).unwrap() == first_pdf, "two PDFs of one ledger differ");
    assert_eq!(std::fs::read(c.root.join("report.csv")).unwrap(), csv.as_bytes());
    let html = c.root.join("report.html");
    assert!(report(&c, &html, &[]).status.success());
    let first_html = std::fs::read(&html).unwrap();
    assert!(report(&c, &html, &[]).status.success());
    assert!(std::fs::read(&html).unwrap() == first_html, "two HTML reports of one ledger differ");
    // No clock in the PDF: no creation or modification date.
    let raw = first_pdf;
    let find = |needle: &[u8]| raw.windows(needle.len()).any(|w| w == needle);
    assert!(!find(b"/CreationDate") && !find(b"/ModDate"), "the PDF carries a date of its own");
}

/// The fraction of pixels in the top `band` of a page that are red (the alert's colour).
fn red_in_top(png: &Path, band: f64) -> f64 {
    let img = common::read(png);
    let rows = (img.height as f64 * band) as u32;
    let mut red = 0usize;
    for y in 0..rows {
        for x in 0..img.width {
            let p = img.pixel(x, y);
            if p[0] > 150 && p[1] < 80 && p[2] < 80 {
                red += 1;
            }
        }
    }
    red as f64 / (rows as f64 * img.width as f64)
}

#[test]
fn a_tampered_ledger_says_so_on_its_first_line_in_red_and_strict_refuses() {
    let c = case();
    // The untampered report has no red at the top.
    let good = c.root.join("good.pdf");
    assert!(report(&c, &good, &[]).status.success());
    tool("pdftoppm", &["-r", "40", "-png", "-f", "1", "-l", "1", s(&good), s(&c.root.join("good"))]);
    let good_png = std::fs::read_dir(&c.root).unwrap().map(|e| e.unwrap().path()).find(|p| {
        p.file_name().unwrap().to_str().unwrap().starts_with("good-") && p.extension().is_some_and(|e| e == "png")
    });
    assert!(red_in_top(&good_png.unwrap(), 0.12) < 0.0005);

    // An altered output file.
    let door = c.root.join("out/door.png");
    let saved = std::fs::read(&door).unwrap();
    let mut changed = saved.clone();
    let n = changed.len() / 2;
    changed[n] ^= 1;
    std::fs::write(&door, &changed).unwrap();
    let bad = c.root.join("bad.pdf");
    let o = report(&c, &bad, &[]);
    assert!(o.status.success(), "a report is written without --strict: {}", stderr(&o));
    let text = pdftotext(&bad);
    let first = text.lines().find(|l| !l.trim().is_empty()).unwrap();
    assert!(first.starts_with("VERIFICATION FAILED (at record "), "{first}");
    let flowing = text.split_whitespace().collect::<Vec<_>>().join(" ");
    assert!(
        flowing.contains("out/door.png: SHA-256 does not match"),
        "where it failed:\n{}",
        &text[..600.min(text.len())]
    );
    assert!(!text.contains("Verification passed"));
    tool("pdftoppm", &["-r", "40", "-png", "-f", "1", "-l", "1", s(&bad), s(&c.root.join("bad"))]);
    let bad_png = std::fs::read_dir(&c.root)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.file_name().unwrap().to_str().unwrap().starts_with("bad-"))
        .unwrap();
    assert!(red_in_top(&bad_png, 0.12) > 0.002, "the failure is not shown in red at the top");

    // --strict refuses: one line, non-zero, nothing written.
    let strict = c.root.join("strict.pdf");
    let o = report(&c, &strict, &["--strict"]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert_eq!(e.trim_end().lines().count(), 1, "{e}");
    assert!(e.contains("verification failed") && e.contains("--strict") && e.contains("record "), "{e}");
    assert!(!strict.exists() && !c.root.join("strict.csv").exists());
    std::fs::write(&door, &saved).unwrap();
    assert!(report(&c, &strict, &["--strict"]).status.success());

    // An edited record (the chain breaks there): the report still describes what it can read.
    let text = std::fs::read_to_string(&c.ledger).unwrap();
    let edited = text.replacen("\"elevation\":-25.0", "\"elevation\":-24.0", 1);
    assert_ne!(edited, text);
    std::fs::write(&c.ledger, edited).unwrap();
    let html = c.root.join("edited.html");
    let o = report(&c, &html, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let page = std::fs::read_to_string(&html).unwrap();
    let body = &page[page.find("<body>").unwrap()..];
    assert!(body.starts_with("<body>\n<p class=\"alert\">VERIFICATION FAILED (at record "), "{}", &body[..200]);
    assert!(body.contains("hash does not match"), "{}", &body[..400]);
}

#[test]
fn the_html_report_is_self_contained_and_escapes_hostile_ledger_text() {
    let c = case();
    // A file whose name is markup, recorded by the real writer.
    let hostile = c.root.join("evidence/<img src=x onerror=alert(1)>.png");
    std::fs::copy(c.root.join("evidence/room.png"), &hostile).unwrap();
    let key = c.root.join("examiner.key");
    let out = c.root.join("out/<script>alert(2)<.png");
    run_ok(&[
        "flatten",
        s(&hostile),
        "-o",
        s(&out),
        "--size",
        "64x48",
        "--ledger",
        s(&c.ledger),
        "--signing-key",
        s(&key),
    ]);
    let html = c.root.join("report.html");
    let o = run(&[
        "report",
        s(&c.ledger),
        "-o",
        s(&html),
        "--public-key",
        s(&c.pubkey),
        "--title",
        "<script>alert(3)</script>",
        "--examiner",
        "O'Brien & \"Sons\"",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let page = std::fs::read_to_string(&html).unwrap();
    let lower = page.to_lowercase();
    assert!(!lower.contains("<script"), "unescaped script");
    assert!(!lower.contains("<img src=x"), "unescaped markup from a path");
    assert!(page.contains("&lt;script&gt;alert(3)&lt;/script&gt;"));
    assert!(page.contains("&lt;img src=x onerror=alert(1)&gt;.png"));
    assert!(page.contains("&lt;script&gt;alert(2)&lt;.png"));
    assert!(page.contains("O&#39;Brien &amp; &quot;Sons&quot;"));
    // One file: every picture inline, nothing fetched.
    let imgs: Vec<&str> = page.match_indices("<img ").map(|(i, _)| &page[i..]).collect();
    assert!(imgs.len() >= 9, "{} pictures", imgs.len());
    for i in &imgs {
        assert!(i.starts_with("<img src=\"data:image/jpeg;base64,"), "{}", &i[..60]);
    }
    for needle in ["http://", "https://", "<link", "src=\"/", "url("] {
        assert!(!lower.contains(needle), "{needle} in a self-contained report");
    }
    assert!(page.contains("@media print"));
    for h in file_hashes(&c.ledger) {
        assert!(page.contains(&h), "{h} not in the HTML report");
    }
    // The PDF of the same ledger shows the same text as text.
    let pdf = c.root.join("report.pdf");
    assert!(run(&["report", s(&c.ledger), "-o", s(&pdf), "--title", "<script>alert(3)</script>"]).status.success());
    assert!(pdftotext(&pdf).contains("<script>alert(3)</script>"));
}

#[test]
fn a_large_ledger_gets_a_summary_an_appendix_and_a_csv() {
    let dir = tempdir();
    let ledger = dir.path().join("ledger.jsonl");
    run_ok(&["ledger", "stress", s(&ledger), "--out", s(&dir.path().join("out")), "--count", "400"]);
    let pdf = dir.path().join("day.pdf");
    let o = run(&["report", s(&ledger), "-o", s(&pdf)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = pdftotext(&pdf);
    assert!(text.contains("Appendix A: every file"));
    assert!(text.contains("summarised here per recording and view"));
    assert!(text.contains("Verification passed: integrity only"));
    let hashes = file_hashes(&ledger);
    assert_eq!(hashes.len(), 400);
    for h in &hashes {
        assert!(text.lines().any(|l| l.contains(h.as_str())), "{h} not in the appendix");
    }
    let csv = std::fs::read_to_string(dir.path().join("day.csv")).unwrap();
    assert_eq!(csv.lines().count(), 401);
    assert!(csv.starts_with("record,time,kind,path,bytes,sha256,"));
}

#[test]
fn bad_requests_are_one_line_errors_and_evidence_is_never_overwritten() {
    let c = case();
    let check = |args: &[&str], want: &str| {
        let o = run(args);
        assert!(!o.status.success(), "{args:?}");
        let e = stderr(&o);
        assert_eq!(e.trim_end().lines().count(), 1, "{e}");
        assert!(e.contains(want), "{args:?}: {e}");
    };
    let l = s(&c.ledger);
    check(&["report", l, "-o", s(&c.root.join("r.docx"))], ".pdf or .html");
    check(&["report", s(&c.root.join("missing.jsonl")), "-o", s(&c.root.join("r.pdf"))], "not found");
    // Never over the ledger: neither the report nor the CSV beside it.
    for name in ["day.html", "day.csv"] {
        let ledger = c.root.join(name);
        run_ok(&["ledger", "stress", s(&ledger), "--out", s(&c.root.join("stress")), "--count", "2"]);
        let before = std::fs::read(&ledger).unwrap();
        check(&["report", s(&ledger), "-o", s(&c.root.join("day.html"))], "would overwrite the ledger");
        assert_eq!(std::fs::read(&ledger).unwrap(), before, "the ledger was touched");
        std::fs::remove_file(&ledger).unwrap();
    }
    // A hostile ledger (not JSON, or a line cut short) gives a report that says it failed.
    let junk = c.root.join("junk.jsonl");
    std::fs::write(&junk, "not a record\n{\"seq\":").unwrap();
    let out = c.root.join("junk.html");
    assert!(run(&["report", s(&junk), "-o", s(&out)]).status.success());
    let page = std::fs::read_to_string(&out).unwrap();
    assert!(page.contains("VERIFICATION FAILED (at record 0)"), "{}", &page[..page.len().min(3000)]);
}
