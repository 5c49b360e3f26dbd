//! The verification result in words, for the front page: what `verify` (run by the report,
//! never re-implemented here) established — integrity, authenticity with the trusted keys'
//! fingerprints, the open tail, the end of the ledger — and what it did not check.

use crate::provenance::{Report, Trust};

/// What the report says about verification.
#[derive(Debug, Clone)]
pub(super) struct Verdict {
    /// True when `verify` passed.
    pub(super) passed: bool,
    /// The headline: "Verification passed …" or "VERIFICATION FAILED: …, at record N".
    pub(super) headline: String,
    /// What was established, one sentence each.
    pub(super) established: Vec<String>,
    /// What was not checked, one sentence each.
    pub(super) not_checked: Vec<String>,
}

/// What the report asked `verify` to check.
#[derive(Debug, Clone, Default)]
pub(super) struct Asked {
    /// Fingerprints of the trusted keys given (`--public-key`), with the file each came from.
    pub(super) trusted: Vec<(String, String)>,
    /// True when outputs were re-created from their recipes (`--reproduce`).
    pub(super) reproduce: bool,
}

fn plural(n: u64, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
}

/// The words for a verification that passed (`Ok`) or failed (`Err`, its one-line message).
pub(super) fn words(result: &Result<Report, String>, asked: &Asked) -> Verdict {
    let mut not_checked = Vec::new();
    if !asked.reproduce {
        not_checked.push(
            "Outputs were not re-created from their recorded inputs and parameters for this report; \
             `flat360 verify --reproduce` does that and compares every byte (see \"How to reproduce\")."
                .to_string(),
        );
    }
    not_checked.push(
        "Truncation back to an earlier signed checkpoint cannot be seen in the ledger alone: compare the last \
         checkpoint printed in this report with a copy kept elsewhere (`flat360 verify --checkpoint FILE`)."
            .to_string(),
    );
    not_checked.push(
        "Record times are the writer's clock, information only: nothing checks them against an outside clock."
            .to_string(),
    );
    not_checked.push(
        "Verification shows that the files are those recorded and were processed as recorded; it says nothing about \
         whether the recordings themselves show what happened (camera clock, placement, earlier handling)."
            .to_string(),
    );
    match result {
        Err(e) => {
            // Where: the record verify names ("record N: …"), when it names one.
            let at = e.match_indices("record ").find_map(|(i, _)| {
                let n: String = e.get(i + 7..).unwrap_or_default().chars().take_while(char::is_ascii_digit).collect();
                (!n.is_empty()).then(|| format!(" (at record {n})"))
            });
            Verdict {
                passed: false,
                headline: format!("VERIFICATION FAILED{}: {e}", at.unwrap_or_default()),
                established: vec![
                    "The ledger did not pass `flat360 verify`: what follows describes the records as they stand and \
                     must not be relied upon until the failure above is explained."
                        .to_string(),
                ],
                not_checked,
            }
        }
        Ok(r) => {
            let mut established = vec![format!(
                "Integrity: all {} are in canonical form and chained by SHA-256 without a break; Merkle tree heads \
                 recomputed and equal at {}; {} verified.",
                plural(r.records, "record", "records"),
                plural(r.checkpoints, "checkpoint", "checkpoints"),
                plural(r.signatures, "signature", "signatures"),
            )];
            established.push(format!(
                "Files: {} (inputs and outputs) re-read and found with their recorded size and SHA-256{}.",
                plural(r.files, "file", "files"),
                if r.frames_records > 0 {
                    format!(
                        "; {} frames in {} checked against their sidecars",
                        r.frames,
                        plural(r.frames_records, "frames record", "frames records")
                    )
                } else {
                    String::new()
                }
            ));
            if asked.reproduce {
                established.push(format!(
                    "Reproduction: {} re-created from the recorded inputs and parameters, bit for bit{}.",
                    plural(r.reproduced, "output", "outputs"),
                    if r.not_reproducible > 0 {
                        format!(" ({} of a live stream cannot be: their source was not kept)", r.not_reproducible)
                    } else {
                        String::new()
                    }
                ));
            }
            let keys = if r.signing_keys.is_empty() { "none".to_string() } else { r.signing_keys.join(", ") };
            let given: Vec<String> = asked.trusted.iter().map(|(fp, file)| format!("{fp} (from {file})")).collect();
            match &r.trust {
                Trust::IntegrityOnly => {
                    established.push(format!(
                        "Authenticity was not checked: no trusted public key was given, so anyone able to write the \
                         file could have produced a consistent ledger (integrity only). Signatures present were \
                         checked against keys the ledger announces itself: {keys}."
                    ));
                    not_checked.insert(
                        0,
                        "Authenticity: give the examiner's public key, obtained independently of the ledger \
                         (`--public-key`)."
                            .to_string(),
                    );
                }
                Trust::Authentic => established.push(format!(
                    "Authenticity: every record is covered by a checkpoint signed by a trusted key. Trusted key \
                     fingerprint(s): {}. Keys that signed: {keys}.",
                    given.join("; ")
                )),
                Trust::OpenTail { covered, uncovered } => {
                    established.push(format!(
                        "Authenticity: records 0 to {} are covered by checkpoints signed by a trusted key ({}); \
                         open tail: the last {} after the last signed checkpoint are not covered by any signature \
                         (a ledger still being written).",
                        covered.saturating_sub(1),
                        given.join("; "),
                        plural(*uncovered, "record", "records"),
                    ));
                    not_checked.insert(
                        0,
                        format!(
                            "The open tail's {} are not vouched for by a signature.",
                            plural(*uncovered, "record", "records")
                        ),
                    );
                }
            }
            if !r.clean_end {
                established.push(
                    "The ledger does not end with a stop record: a writer may still have been running when it was \
                     copied."
                        .to_string(),
                );
            }
            let headline = match &r.trust {
                Trust::Authentic => {
                    "Verification passed: integrity and authenticity (signed by a trusted key)".to_string()
                }
                Trust::OpenTail { .. } => {
                    "Verification passed with an open tail: integrity; authenticity up to the last signed checkpoint"
                        .to_string()
                }
                Trust::IntegrityOnly => "Verification passed: integrity only (no trusted key given)".to_string(),
            };
            Verdict { passed: true, headline, established, not_checked }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failure_names_its_record_when_verify_does() {
        let v = words(&Err("l.jsonl: cannot decode: record 12: hash does not match".into()), &Asked::default());
        assert!(!v.passed);
        assert!(v.headline.starts_with("VERIFICATION FAILED (at record 12): "), "{}", v.headline);
        let v = words(&Err("k.txt: cannot decode: kept checkpoint: not a record".into()), &Asked::default());
        assert!(v.headline.starts_with("VERIFICATION FAILED: k.txt"), "{}", v.headline);
    }

    #[test]
    fn an_open_tail_and_a_missing_key_are_said_and_listed_as_not_checked() {
        let asked = Asked { trusted: vec![("ab".repeat(32), "k.pub".into())], reproduce: false };
        let r = Report { records: 9, trust: Trust::OpenTail { covered: 6, uncovered: 3 }, ..Report::default() };
        let v = words(&Ok(r), &asked);
        assert!(v.passed && v.headline.contains("open tail"));
        assert!(v.established.iter().any(|s| s.contains("records 0 to 5") && s.contains(&"ab".repeat(32))));
        assert!(v.not_checked.iter().any(|s| s.contains("3 records")));
        let v = words(&Ok(Report { records: 2, ..Report::default() }), &Asked::default());
        assert!(v.headline.contains("integrity only"));
        assert!(v.not_checked.first().is_some_and(|s| s.starts_with("Authenticity")));
        assert!(v.not_checked.iter().any(|s| s.contains("--reproduce")));
    }
}
