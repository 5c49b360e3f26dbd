//! Ledger throughput with durability on this machine: records per second when every record is
//! made durable on its own (one fsync each), with group commit from one producer, and through
//! the writer thread with several producers; and the ledger's cost per flattened frame.
//!
//!     cargo run --release --example ledger_bench

use flat360::provenance::{Kind, Ledger, LedgerWriter};
use serde_json::json;
use std::time::Instant;

fn frame_body(i: u64) -> serde_json::Value {
    json!({ "index": i, "pts": i * 1001, "time_base": "1/30000", "sha256": format!("{:064x}", i), "width": 3840, "height": 1920 })
}

fn main() {
    let dir = tempfile::tempdir().expect("temporary folder");
    // One fsync per record.
    {
        let (mut l, _) = Ledger::open(&dir.path().join("each.jsonl"), None).unwrap();
        let n = 2000;
        let t = Instant::now();
        for i in 0..n {
            l.append_json(Kind::Frame, frame_body(i)).unwrap();
            l.commit().unwrap();
        }
        let s = t.elapsed().as_secs_f64();
        println!("fsync per record:        {:>9.0} records/s ({n} records in {s:.2} s)", n as f64 / s);
        l.close().unwrap();
    }
    // Group commit, one producer, groups of G.
    for g in [16u64, 256, 4096] {
        let (mut l, _) = Ledger::open(&dir.path().join(format!("group{g}.jsonl")), None).unwrap();
        let n = 200_000;
        let t = Instant::now();
        for i in 0..n {
            l.append_json(Kind::Frame, frame_body(i)).unwrap();
            if (i + 1) % g == 0 {
                l.commit().unwrap();
            }
        }
        l.commit().unwrap();
        let s = t.elapsed().as_secs_f64();
        println!("group commit of {g:>4}:    {:>9.0} records/s ({n} records in {s:.2} s)", n as f64 / s);
        l.close().unwrap();
    }
    // The writer thread, 8 producers each waiting for its acknowledgement (durable records).
    {
        let (l, _) = Ledger::open(&dir.path().join("writer.jsonl"), None).unwrap();
        let w = LedgerWriter::spawn(l);
        let per = 10_000u64;
        let producers = 8u64;
        let t = Instant::now();
        std::thread::scope(|s| {
            for p in 0..producers {
                let c = w.client();
                s.spawn(move || {
                    for i in 0..per {
                        c.append_json(Kind::Frame, frame_body(p * per + i)).unwrap();
                    }
                });
            }
        });
        let secs = t.elapsed().as_secs_f64();
        let n = per * producers;
        println!(
            "writer thread, {producers} producers: {:>9.0} acknowledged records/s ({n} in {secs:.2} s)",
            n as f64 / secs
        );
        w.close().unwrap();
    }
    // Cost per flattened frame: one frame record and four output records (4 views).
    {
        let (mut l, _) = Ledger::open(&dir.path().join("frames.jsonl"), None).unwrap();
        let frames = 20_000u64;
        let t = Instant::now();
        for i in 0..frames {
            l.append_json(Kind::Frame, frame_body(i)).unwrap();
            for v in 0..4 {
                l.append_json(Kind::Output, json!({ "frame": i, "view": v, "path": format!("/var/lib/flat360/out/cam/v{v}/{i:06}.png"), "sha256": format!("{:064x}", i * 4 + v), "size": 1_234_567, "lut_sha256": format!("{:064x}", v) })).unwrap();
            }
            if (i + 1) % 30 == 0 {
                l.commit().unwrap();
            }
        }
        l.commit().unwrap();
        let s = t.elapsed().as_secs_f64();
        println!(
            "per flattened frame (1 frame + 4 output records, commit per second of video): {:.1} µs",
            s / frames as f64 * 1e6
        );
        l.close().unwrap();
    }
}
