//! One type per record kind's body (docs/ledger.md, "Kinds and their bodies"): what a writer
//! appends and what a reader gets back, so the schema lives here and in the document, not in
//! string literals spread over the crate.
//!
//! A body is written through the canonical writer (`record::encode` over its
//! `serde_json::Value`), so the bytes are what the member names, the Rust types (a whole
//! number is an integer, a measured value a float) and `Option`s say: a member that is `None`
//! is left out unless the format writes it as `null` (then the field is a plain `Option`
//! without `skip_serializing_if`). `tests/ledger_bytes.rs` holds every route's records to the
//! bytes written before these types existed.
//!
//! Readers deserialize leniently: every member a ledger of an earlier version may lack has a
//! default, and members this version does not know are ignored (`verify` checks the line
//! itself, not these types).
//!
//! Paths are typed: [`FileName`] (a record's own file: `path`, with `abs_path` when relative and
//! `*_bytes` when not UTF-8) and [`RecordedPath`] (a path written as text inside a body: a
//! recipe's input, a frames record's recording, a retired output). [`Body::localise`] puts each
//! into the ledger's recorded form (docs/ledger.md "Paths") before the body is written.
//!
//! Nested objects that belong to the modules above (the resolved camera and view plan, the
//! camera and view as given, a measurement's clicks and result) are carried as JSON values:
//! their types live in `geometry`, `config` and `measure`, which this module never imports.

use super::paths::Base;
use super::record::Kind;
use serde::{Deserialize, Serialize};
use serde_json::Value;

mod daemon;
mod names;
mod output;
mod records;

pub use daemon::{
    ClusterIdentity, Config, Connect, Damage, Disconnect, Duplicate, Failed, Gap, Interrupted, Processed, Reload,
    Session, Summary, Superseded, Watched,
};
pub use names::{lossless, FileName, RecordedPath, Sha256};
pub use output::{FrameRecipe, Frames, Output, Recipe, RecipeInput, StillRecipe};
pub use records::{
    Checkpoint, ErrorRecord, Extract, Frame, Input, Measure, Program, Recovery, Retired, Rotation, Start, Stop,
};

/// A record body: its kind, and how its paths are put into the ledger's recorded form.
pub trait Body: Serialize {
    /// The record kind a body of this type is written as.
    const KIND: Kind;

    /// Rewrites the paths the caller gave (absolute, or relative to the current folder) into
    /// the ledger's recorded form. Bodies without paths do nothing.
    fn localise(&mut self, _base: &Base) {}
}

/// A body as JSON, its paths in recorded form: what the ledger encodes.
pub fn encode<B: Body>(mut body: B, base: &Base) -> crate::error::Result<(Kind, Value)> {
    body.localise(base);
    let v = serde_json::to_value(&body)
        .map_err(|e| crate::error::Error::Internal(format!("a {} record body: {e}", B::KIND)))?;
    Ok((B::KIND, v))
}

/// A body read back from a record, leniently (see the module's documentation).
pub fn read<T: for<'de> Deserialize<'de>>(body: &Value) -> Option<T> {
    T::deserialize(body).ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;
    use std::path::Path;

    fn written<B: Body>(b: B) -> Value {
        encode(b, &Base::of_ledger(Path::new("/nowhere/ledger.jsonl"))).unwrap().1
    }

    /// The stream and reload records, which no deterministic route writes (a live source's
    /// timing, a signal), against the literals their writers used before these types.
    #[test]
    fn timed_kinds_are_written_as_before() {
        let (camera, shown, session) = ("door", "rtsp://u:***@cam/1", 3u64);
        let s = |frames, dropped, reason: &str, retry: Option<f64>, url: bool| Session {
            camera: camera.into(),
            url: url.then(|| shown.into()),
            session,
            frames: Some(frames),
            dropped: Some(dropped),
            reason: Some(reason.into()),
            retry_in_s: retry,
        };
        let connect = Session { camera: camera.into(), url: Some(shown.into()), session, ..Session::default() };
        assert_eq!(written(Connect(connect)), json!({ "camera": camera, "url": shown, "session": session }));
        assert_eq!(
            written(Disconnect(s(10, 1, "stopped", None, false))),
            json!({ "camera": camera, "session": session, "frames": 10u64, "dropped": 1u64, "reason": "stopped" })
        );
        assert_eq!(
            written(Gap(s(10, 1, "eof", Some(2.5), true))),
            json!({ "camera": camera, "url": shown, "session": session, "frames": 10u64, "dropped": 1u64,
                    "reason": "eof", "retry_in_s": 2.5 })
        );
        let taken = "taken over: the instance that owned the camera stopped renewing its lease";
        assert_eq!(
            written(Gap(Session { session: 0, ..s(0, 0, taken, Some(0.0), true) })),
            json!({ "camera": camera, "url": shown, "session": 0, "frames": 0, "dropped": 0,
                    "reason": taken, "retry_in_s": 0.0 })
        );
        let changed = vec!["ledger".to_string()];
        assert_eq!(
            written(Reload { refused: Some(changed.clone()), reason: Some("needs a restart".into()), cameras: None }),
            json!({ "refused": changed, "reason": "needs a restart" })
        );
        assert_eq!(
            written(Reload { cameras: Some(vec!["a".into(), "b".into()]), ..Reload::default() }),
            json!({ "cameras": ["a", "b"] })
        );
        let sha = "ab".repeat(32);
        let p = Path::new("/rec/cam/clip.mp4");
        for (reason, frames) in [(None, 7u64), (Some("another instance took the recording over"), 9)] {
            let mut want = json!({ "camera": camera, "path": "/rec/cam/clip.mp4", "sha256": sha, "frames": frames });
            if let Some(r) = reason {
                want["reason"] = json!(r);
            }
            let got =
                written(Interrupted { of: Watched::new(camera, p, &sha), frames, reason: reason.map(String::from) });
            assert_eq!(got, want);
        }
    }

    #[test]
    fn a_name_that_is_not_utf8_keeps_its_bytes_both_ways() {
        use std::os::unix::ffi::OsStrExt;
        let raw = std::ffi::OsStr::from_bytes(b"/rec/bad\xff.mp4");
        let got = written(Failed { of: Watched::new("c", Path::new(raw), "00"), reason: "r".into() });
        assert_eq!(got["path"], json!("/rec/bad\u{fffd}.mp4"));
        assert_eq!(got["path_bytes"], json!(hex::encode(raw.as_bytes())));
        let back: Failed = read(&got).unwrap();
        assert_eq!(back.of.file.path.as_os_str(), raw);
    }

    #[test]
    fn inputs_are_localised_through_their_type() {
        let base = Base::of_ledger(Path::new("/case/ledger.jsonl"));
        let i = Input {
            file: FileName::given(Path::new("/case/evidence/clip.mp4")),
            size: Some(3),
            sha256: Some("00".into()),
            command: Some("run".into()),
            camera: Some("c".into()),
            ..Input::default()
        };
        let (_, v) = encode(i, &base).unwrap();
        assert_eq!(
            v,
            json!({ "path": "evidence/clip.mp4", "abs_path": "/case/evidence/clip.mp4", "size": 3, "sha256": "00",
                    "command": "run", "camera": "c" })
        );
        let s = Input { url: Some("rtsp://a:b@h/x".into()), command: Some("flatten".into()), ..Input::default() };
        assert_eq!(encode(s, &base).unwrap().1, json!({ "url": "rtsp://a:***@h/x", "command": "flatten" }));
        let r = Retired { paths: vec![RecordedPath("/case/out/a.png".into())], reason: "x".into() };
        assert_eq!(encode(r, &base).unwrap().1, json!({ "paths": ["out/a.png"], "reason": "x" }));
    }

    #[test]
    fn recipes_dispatch_on_their_op_and_read_back() {
        let r = Recipe::ExtractFrame(FrameRecipe {
            input: RecipeInput::file(Path::new("/a/b.mp4"), Some("ff".into())),
            frame: Some(4),
            camera: json!({"projection": "equirect"}),
            view: Value::Null,
            format: json!("png"),
            quality: json!(95),
        });
        let v = serde_json::to_value(&r).unwrap();
        assert_eq!(v["op"], "extract-frame");
        assert_eq!(v["input"], json!({ "path": "/a/b.mp4", "sha256": "ff" }));
        let back: Recipe = serde_json::from_value(v).unwrap();
        assert_eq!(back, r);
        assert!(serde_json::from_value::<Recipe>(json!({ "op": "paint" })).is_err());
        let stream = RecipeInput::stream("rtsp://u:pw@cam/1");
        assert_eq!(stream.url.as_deref(), Some("rtsp://u:***@cam/1"));
    }
}
