//! The validation table of `flat360 calibrate` (docs/calibration.md): the synthetic room
//! rendered by ceiling fisheyes with known image circles (off-centre, cut off by the frame),
//! every lens model calibrate fits, fov 160–220°, tilts up to 10°, noise, JPEG, a dark scene
//! and burnt-in text; the clicks computed from the truth with 0.5 px jitter. Prints one
//! Markdown table of the errors against the truth and a summary.
//!
//!     cargo run --release --example calibration_table
//!     cargo run --release --example calibration_table -- --kb     (Kannala–Brandt)
//!     cargo run --release --example calibration_table -- --auto   (lines found automatically)
//!
//! `--circle-coverage [N]`: instead, N (default 200) random image-circle trials and how often
//! the truth is within 2σ of the centre and radius found (docs/calibration.md, "Image circle");
//! with `CIRCLE_TRIALS=1` in the environment each trial's errors and sigmas on stderr.

#[path = "../tests/common/calibration_cases.rs"]
mod cases;

use cases::{circle_trial, run, run_circle, run_dual, Case, CircleTrial, DualCase};
use flat360::config::LensKind;

fn table() -> Vec<Case> {
    use LensKind::*;
    let mut v = Vec::new();
    let mut add = |c: Case| v.push(c);
    add(Case::new("equidistant 185", Equidistant, 185.0));
    add(Case::new("equidistant 160", Equidistant, 160.0));
    add(Case::new("equidistant 220", Equidistant, 220.0));
    add(Case::new("equisolid 170", Equisolid, 170.0));
    add(Case::new("equisolid 200", Equisolid, 200.0));
    add(Case::new("stereographic 160", Stereographic, 160.0));
    add(Case::new("stereographic 200", Stereographic, 200.0));
    add(Case::new("orthographic 180", Orthographic, 180.0));
    add(Case { pitch: 7.0, roll: -4.0, ..Case::new("equidistant 190, pitch 7°, roll −4°", Equidistant, 190.0) });
    add(Case { pitch: -10.0, roll: 9.5, ..Case::new("equisolid 180, pitch −10°, roll 9.5°", Equisolid, 180.0) });
    add(Case { pitch: 4.0, ..Case::new("stereographic 210, pitch 4°", Stereographic, 210.0) });
    add(Case::new("orthographic 160", Orthographic, 160.0));
    add(Case { noise: 4.0, jpeg: Some(75), ..Case::new("equidistant 185, noise σ4 + JPEG q75", Equidistant, 185.0) });
    add(Case { jpeg: Some(50), ..Case::new("stereographic 170, JPEG q50", Stereographic, 170.0) });
    add(Case { light: 0.3, noise: 2.0, ..Case::new("equidistant 180, dark scene (30%)", Equidistant, 180.0) });
    add(Case { text: true, ..Case::new("equidistant 180, burnt-in text", Equidistant, 180.0) });
    add(Case {
        center: [512.7, 300.2],
        radius: 420.0,
        ..Case::new("equidistant 200, circle cut off top and bottom", Equidistant, 200.0)
    });
    add(Case {
        size: [1280, 720],
        center: [641.1, 358.9],
        radius: 560.5,
        pitch: 5.0,
        noise: 3.0,
        jpeg: Some(85),
        ..Case::new("equisolid 190, cut off, pitch 5°, noise + JPEG q85", Equisolid, 190.0)
    });
    v
}

fn dual_table() -> Vec<(DualCase, bool, bool)> {
    vec![
        (DualCase::new("fov 200, lens 1 turned 1.2/−0.8/0.6°", 200.0, [1.2, -0.8, 0.6]), true, false),
        (DualCase::new("fov 195, not turned", 195.0, [0.0, 0.0, 0.0]), true, false),
        (DualCase::new("fov 205, turned −2/1/−1.5°", 205.0, [-2.0, 1.0, -1.5]), true, false),
        (DualCase::new("fov 200, turned 1.2/−0.8/0.6°, roll searched", 200.0, [1.2, -0.8, 0.6]), false, false),
        (
            DualCase {
                roll: [-90.0, -90.0],
                ..DualCase::new("fov 196, rolls −90/−90, roll searched", 196.0, [0.0, 0.7, 0.0])
            },
            false,
            false,
        ),
        (
            DualCase {
                noise: 3.0,
                jpeg: Some(80),
                ..DualCase::new("fov 198, turned 0.5/0.5/0.5°, noise + JPEG q80", 198.0, [0.5, 0.5, 0.5])
            },
            true,
            false,
        ),
        (
            DualCase {
                fov: [197.0, 201.0],
                ..DualCase::new("fov 197 and 201, --fov-per-lens", 197.0, [0.8, 0.0, 0.0])
            },
            true,
            true,
        ),
    ]
}

fn dual() {
    println!();
    println!("| dual-fisheye case (960×480, from 190° and 180°) | fov error ° (σ) | lens 1 turn error ° | yaw / pitch / roll σ ° | misalignment before px | after px (σ) |");
    println!("|---|---|---|---|---|---|");
    for (c, roll_given, per_lens) in dual_table() {
        let (_, e) = run_dual(&c, roll_given, per_lens);
        let fov = if per_lens {
            format!("{:+.3} ({:.3}), {:+.3} ({:.3})", e.fov[0], e.fov_sigma[0], e.fov[1], e.fov_sigma[1])
        } else {
            format!("{:+.3} ({:.3})", e.fov[0], e.fov_sigma[0])
        };
        let after = if e.after_px.is_finite() {
            format!("{:.2} ({:.2})", e.after_px, e.after_px_sigma)
        } else {
            "no clear match".into()
        };
        println!(
            "| {} | {fov} | {:.3} | {:.3} / {:.3} / {:.3} | {:.1} | {after} |",
            c.name, e.turn_angle, e.turn_sigma[0], e.turn_sigma[1], e.turn_sigma[2], e.before_px
        );
    }
}

fn kb_table() -> Vec<Case> {
    use LensKind::*;
    vec![
        Case {
            k: Some([-0.03, 0.002, 0.0, 0.0]), ..Case::new("k −0.03, 0.002; 190°, 6 lines", KannalaBrandt, 190.0)
        },
        Case {
            k: Some([-0.03, 0.002, 0.0, 0.0]),
            extra_lines: true,
            ..Case::new("k −0.03, 0.002; 190°, 14 lines", KannalaBrandt, 190.0)
        },
        Case {
            k: Some([0.02, -0.01, 0.003, -0.0005]),
            extra_lines: true,
            ..Case::new("k 0.02, −0.01, 0.003, −0.0005; 200°, 14 lines", KannalaBrandt, 200.0)
        },
        Case {
            k: Some([0.05, 0.0, 0.0, 0.0]),
            extra_lines: true,
            pitch: 5.0,
            noise: 3.0,
            jpeg: Some(85),
            ..Case::new("k 0.05; 170°, pitch 5°, noise + JPEG q85, 14 lines", KannalaBrandt, 170.0)
        },
        Case {
            k: Some([-1.0 / 24.0, 1.0 / 1920.0, 0.0, 0.0]),
            extra_lines: true,
            ..Case::new("k −1/24, 1/1920 (≈ equisolid); 180°, 14 lines", KannalaBrandt, 180.0)
        },
    ]
}

fn kb() {
    println!();
    println!("| Kannala–Brandt case (`--lens kannala-brandt`) | fov error ° (σ) | k found (σ), k1..kn fitted | θ(r) error ° (max over the circle) | tilt error ° (σ) |");
    println!("|---|---|---|---|---|");
    for c in kb_table() {
        let (cal, e) = run(&c, true, true);
        let f = cal.lens_fit.as_ref().expect("fitted");
        let (k, ks) = (f.k.unwrap_or_default(), f.k_sigma.unwrap_or_default());
        let ks_text: Vec<String> = (0..f.k_fitted).map(|j| format!("{:+.4} ({:.4})", k[j], ks[j])).collect();
        println!(
            "| {} | {:+.2} ({:.2}) | {} | {:.2} | {:.2} ({:.2}) |",
            c.name,
            e.fov_deg,
            e.fov_sigma,
            ks_text.join(", "),
            e.theta_deg,
            e.tilt_deg,
            e.tilt_sigma
        );
    }
}

/// The same cases with no clicked lines: the lines found in the frame (`calibrate::lines`).
fn auto() {
    println!("| case, lines found automatically | fov error ° (σ) | lens found | lines used of candidates (edge chains) | points' rms px | time s |");
    println!("|---|---|---|---|---|---|");
    let (mut worst, mut within, mut right, mut n) = (0.0f64, 0, 0, 0);
    let only = std::env::var("CASES").unwrap_or_default();
    for c in table().into_iter().filter(|c| only.is_empty() || only.split(';').any(|o| c.name == o)) {
        let c = Case { auto_lines: true, ..c };
        let t0 = std::time::Instant::now();
        let (cal, e) = run(&c, true, false);
        let secs = t0.elapsed().as_secs_f64();
        let a = cal.auto_lines.as_ref().expect("searched");
        n += 1;
        let found = if a.used > 0 {
            worst = worst.max(e.fov_deg.abs());
            within += (e.fov_deg.abs() <= 1.0) as usize;
            right += (e.lens_found == c.lens) as usize;
            format!(
                "| {:+.2} ({:.2}) | {}{}{} | {} of {} ({}) | {:.2} |",
                e.fov_deg,
                e.fov_sigma,
                e.lens_found.name(),
                if e.lens_found == c.lens { "" } else { " ✗" },
                if e.lens_distinguished { "" } else { " (not distinguished)" },
                a.used,
                a.candidates,
                a.chains,
                a.point_rms_px.unwrap_or(f64::NAN)
            )
        } else {
            format!("| not found | — | 0 of {} ({}) | — |", a.candidates, a.chains)
        };
        println!("| {} {found} {secs:.1} |", c.name);
    }
    println!();
    println!("fov within 1° in {within} of {n} cases (worst {worst:.2}°); lens model right in {right} of {n}");
}

/// The coverage table of the image circle's one-sigma over `n` random trials.
fn circle_coverage(n: u64) {
    let mut rows: Vec<(&str, Vec<CircleTrial>)> =
        ["all", "cut off by the frame", "fov 180° (rim at the walls)", "dark scene (< 50 %)", "JPEG"]
            .iter()
            .map(|g| (*g, Vec::new()))
            .collect();
    let mut failed = 0;
    for i in 0..n {
        let c = circle_trial(i, false);
        let t = match run_circle(&c) {
            Ok(t) => t,
            Err(e) => {
                eprintln!("trial {i}: {e}");
                failed += 1;
                continue;
            }
        };
        if std::env::var_os("CIRCLE_TRIALS").is_some() {
            eprintln!(
                "{i}: {:?} fov {:.0} light {:.2} jpeg {:?} err {:+.3} {:+.3} {:+.3} sig {:.3} {:.3} {:.3}",
                c.lens, c.fov, c.light, c.jpeg, t.error[0], t.error[1], t.error[2], t.sigma[0], t.sigma[1], t.sigma[2]
            );
        }
        let cut = c.center[1] - c.radius < 0.0 || c.center[1] + c.radius > c.size[1] as f64;
        let groups = [true, cut, c.fov == 180.0, c.light < 0.5, c.jpeg.is_some()];
        for (row, g) in rows.iter_mut().zip(groups) {
            if g {
                row.1.push(t);
            }
        }
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    };
    println!("| trials | n | within 2σ: centre x / y / radius | median σ px: x / y / radius | median abs error px: x / y / radius |");
    println!("|---|---|---|---|---|");
    for (name, ts) in &rows {
        let cov = |k: usize| {
            100.0 * ts.iter().filter(|t| t.error[k].abs() <= 2.0 * t.sigma[k]).count() as f64 / ts.len().max(1) as f64
        };
        let ms = |k: usize| median(ts.iter().map(|t| t.sigma[k]).collect());
        let me = |k: usize| median(ts.iter().map(|t| t.error[k].abs()).collect());
        println!(
            "| {name} | {} | {:.0} % / {:.0} % / {:.0} % | {:.3} / {:.3} / {:.3} | {:.3} / {:.3} / {:.3} |",
            ts.len(),
            cov(0),
            cov(1),
            cov(2),
            ms(0),
            ms(1),
            ms(2),
            me(0),
            me(1),
            me(2)
        );
    }
    if failed > 0 {
        println!();
        println!("{failed} of {n} trials found no circle");
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(at) = args.iter().position(|a| a == "--circle-coverage") {
        circle_coverage(args.get(at + 1).and_then(|n| n.parse().ok()).unwrap_or(200));
        return;
    }
    if args.iter().any(|a| a == "--auto") {
        auto();
        return;
    }
    if args.iter().any(|a| a == "--kb") {
        kb();
        return;
    }
    println!(
        "| case | centre error px (σ) | radius error % (σ) | fov error ° (σ) | lens found | tilt true ° | tilt error ° (σ) |"
    );
    println!("|---|---|---|---|---|---|---|");
    let (mut worst_c, mut worst_r, mut worst_f, mut worst_t) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut right_lens = (0, 0);
    for c in table() {
        let (_, e) = run(&c, true, true);
        worst_c = worst_c.max(e.center_px);
        worst_r = worst_r.max(e.radius_pct);
        worst_f = worst_f.max(e.fov_deg.abs());
        worst_t = worst_t.max(e.tilt_deg);
        let ok = e.lens_found == c.lens;
        right_lens.0 += ok as usize;
        right_lens.1 += 1;
        println!(
            "| {} | {:.3} ({:.3}) | {:.3} ({:.3}) | {:+.2} ({:.2}) | {}{}{} | {:.1} | {:.2} ({:.2}) |",
            c.name,
            e.center_px,
            e.center_sigma,
            e.radius_pct,
            e.radius_sigma_pct,
            e.fov_deg,
            e.fov_sigma,
            e.lens_found.name(),
            if ok { "" } else { " ✗" },
            if e.lens_distinguished { "" } else { " (not distinguished)" },
            e.tilt_true,
            e.tilt_deg,
            e.tilt_sigma,
        );
    }
    println!();
    println!(
        "worst: centre {worst_c:.3} px, radius {worst_r:.3} %, fov {worst_f:.2}°, tilt {worst_t:.2}°; \
         lens model right in {} of {} cases",
        right_lens.0, right_lens.1
    );
    kb();
    dual();
}
