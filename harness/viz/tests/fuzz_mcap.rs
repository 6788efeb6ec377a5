//! No-panic, no-abort fuzzing of the MCAP readers (`read_recording` for
//! replay and render, and `mcap_corpus`'s reader behind `kind: mcap`), in
//! the manner of scenarios/tests/fuzz_parsers.rs: proptest draws a short
//! list of byte mutations of a real recording and of a real scene corpus
//! (bit flips, truncation, insertion, deletion) and a second kind that
//! overwrites the length fields the format trusts (record lengths, a
//! chunk's compressed and decompressed sizes, the footer), which is where
//! the `mcap` crate's own readers panicked (a damaged footer) or aborted
//! (one flipped bit in a zstd frame header asking for an exabyte-scale
//! allocation). Every input must
//! give `Ok` or `Err`; whatever reads is also replayed. The regressions
//! of those two crashes are pinned by name below. `FUZZ_CASES=N` runs N
//! cases per property for a longer search.

use harness_core::synthetic::benchmark_scene;
use harness_scenarios::mcap_corpus::{read_corpus, read_messages, write_corpus};
use harness_viz::{DecisionTrace, EpisodeMeta, RecordedAction};
use proptest::prelude::*;
use std::path::PathBuf;
use std::sync::OnceLock;

fn temp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("harness-fuzz-mcap-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A recording of a short scripted episode on the benchmark scene.
fn recording_bytes() -> &'static Vec<u8> {
    static BYTES: OnceLock<Vec<u8>> = OnceLock::new();
    BYTES.get_or_init(|| {
        let scene = benchmark_scene();
        let meta = EpisodeMeta {
            suite: "fuzz".into(),
            agent: "scripted".into(),
            scenario_index: 0,
            scenario_id: scene.id.clone(),
            episode: 0,
            seed: 1,
            action_repeat: 5,
            other_agents: Default::default(),
            metrics: Default::default(),
        };
        let decisions: Vec<DecisionTrace> = (scene.current_index..scene.num_steps() - 1)
            .step_by(5)
            .map(|step| DecisionTrace {
                step: step as u32,
                action: RecordedAction::Bicycle {
                    accel: 1.0,
                    curvature: 0.01,
                },
                candidates: Vec::new(),
            })
            .collect();
        let trace = harness_viz::replay(&meta, &scene, &decisions).unwrap();
        let path = temp("sample").join("rec.mcap");
        harness_viz::write_recording(&trace, &path).unwrap();
        std::fs::read(&path).unwrap()
    })
}

/// A scene corpus of two procedural scenes.
fn corpus_bytes() -> &'static Vec<u8> {
    static BYTES: OnceLock<Vec<u8>> = OnceLock::new();
    BYTES.get_or_init(|| {
        let params = harness_scenarios::ProceduralParams::default();
        let scenes: Vec<_> = (0..2)
            .map(|i| harness_scenarios::generate_scene(&params, 3, i))
            .collect();
        let path = temp("corpus").join("c.mcap");
        write_corpus(&scenes, &path).unwrap();
        std::fs::read(&path).unwrap()
    })
}

/// (offset, opcode) of every top-level record of a well-formed file.
fn top_records(bytes: &[u8]) -> Vec<(usize, u8)> {
    let mut out = Vec::new();
    let mut at: usize = 8;
    while bytes.len() >= 8 && at.checked_add(9).is_some_and(|end| end <= bytes.len() - 8) {
        let op = bytes[at];
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        out.push((at, op));
        at = at.saturating_add(9).saturating_add(len);
    }
    out
}

#[derive(Clone, Debug)]
enum Mutation {
    Flip {
        at: f64,
        bit: u8,
    },
    Truncate {
        keep: f64,
    },
    Insert {
        at: f64,
        bytes: Vec<u8>,
    },
    Delete {
        at: f64,
        len: usize,
    },
    /// Overwrite a little-endian u64 field of a record: `field` 0 is the
    /// record length, 1..=3 a chunk's start/end time and decompressed size,
    /// 4 its compressed size.
    Field {
        record: f64,
        field: u8,
        value: u64,
    },
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let value = prop_oneof![
        any::<u64>(),
        Just(u64::MAX),
        Just(3_200_000_000_000_000_000u64),
        Just(0u64),
        (0u64..1 << 24),
    ];
    prop_oneof![
        (0.0..1.0f64, 0u8..8).prop_map(|(at, bit)| Mutation::Flip { at, bit }),
        (0.0..1.0f64).prop_map(|keep| Mutation::Truncate { keep }),
        (0.0..1.0f64, proptest::collection::vec(any::<u8>(), 1..16))
            .prop_map(|(at, bytes)| Mutation::Insert { at, bytes }),
        (0.0..1.0f64, 1usize..256).prop_map(|(at, len)| Mutation::Delete { at, len }),
        (0.0..1.0f64, 0u8..5, value).prop_map(|(record, field, value)| Mutation::Field { record, field, value }),
    ]
}

fn position(len: usize, at: f64) -> usize {
    ((len as f64) * at) as usize
}

fn apply(bytes: &mut Vec<u8>, mutations: &[Mutation]) {
    for m in mutations {
        match m {
            Mutation::Flip { at, bit } => {
                if !bytes.is_empty() {
                    let i = position(bytes.len() - 1, *at);
                    bytes[i] ^= 1 << bit;
                }
            }
            Mutation::Truncate { keep } => bytes.truncate(position(bytes.len(), *keep)),
            Mutation::Insert { at, bytes: new } => {
                let i = position(bytes.len(), *at);
                bytes.splice(i..i, new.iter().copied());
            }
            Mutation::Delete { at, len } => {
                let i = position(bytes.len(), *at);
                let end = (i + len).min(bytes.len());
                bytes.drain(i..end);
            }
            Mutation::Field { record, field, value } => {
                if bytes.len() < 16 {
                    continue;
                }
                let recs = top_records(bytes);
                if recs.is_empty() {
                    continue;
                }
                let (at, op) = recs[position(recs.len() - 1, *record)];
                let offset = match (*field, op) {
                    (0, _) => at + 1,
                    (1..=3, 0x06) => at + 9 + 8 * (*field as usize - 1),
                    // After start, end, size, CRC and the compression string.
                    (4, 0x06) => {
                        let s = at + 9 + 28;
                        let n = bytes
                            .get(s..s + 4)
                            .map_or(0, |b| u32::from_le_bytes(b.try_into().unwrap()) as usize);
                        s + 4 + n
                    }
                    _ => at + 1,
                };
                if let Some(dst) = bytes.get_mut(offset..offset + 8) {
                    dst.copy_from_slice(&value.to_le_bytes());
                }
            }
        }
    }
}

/// Reads `bytes` as a recording (and replays it when it reads) and as a
/// corpus; only a panic or an abort fails.
fn read_all_ways(bytes: &[u8], dir: &std::path::Path) {
    let _ = read_messages(bytes, "fuzz.mcap");
    let path = dir.join("fuzz.mcap");
    std::fs::write(&path, bytes).unwrap();
    if let Ok(rec) = harness_viz::read_recording(&path) {
        let _ = rec.replay(&path);
    }
    let _ = read_corpus(&path);
}

fn cases(default: u32) -> u32 {
    std::env::var("FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases(96)))]

    #[test]
    fn mutated_recordings_never_panic(ms in proptest::collection::vec(mutation(), 1..5)) {
        let mut bytes = recording_bytes().clone();
        apply(&mut bytes, &ms);
        read_all_ways(&bytes, &temp("rec-case"));
    }

    #[test]
    fn mutated_corpora_never_panic(ms in proptest::collection::vec(mutation(), 1..5)) {
        let mut bytes = corpus_bytes().clone();
        apply(&mut bytes, &ms);
        read_all_ways(&bytes, &temp("corpus-case"));
    }
}

/// The strict reader returns what the `mcap` crate returns for good files.
#[test]
fn the_strict_reader_agrees_with_the_mcap_crate_on_good_files() {
    for bytes in [recording_bytes(), corpus_bytes()] {
        let ours = read_messages(bytes, "good.mcap").unwrap();
        let theirs: Vec<(String, u64, Vec<u8>)> = mcap::MessageStream::new(bytes)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                (m.channel.topic.clone(), m.log_time, m.data.into_owned())
            })
            .collect();
        assert_eq!(ours, theirs);
        assert!(!ours.is_empty());
    }
}

/// A chunk whose decompressed size has one high bit set (3.2e18 bytes)
/// aborted the process inside the `mcap` crate; now it is an error naming
/// the chunk and the limit.
#[test]
fn a_chunk_declaring_exabytes_is_an_error_not_an_abort() {
    let mut bytes = recording_bytes().clone();
    let (at, _) = *top_records(&bytes).iter().find(|(_, op)| *op == 0x06).expect("a chunk");
    let size = at + 9 + 16;
    let declared = u64::from_le_bytes(bytes[size..size + 8].try_into().unwrap());
    bytes[size..size + 8].copy_from_slice(&(declared | (1 << 61) | (1 << 60)).to_le_bytes());
    let e = read_messages(&bytes, "big.mcap").unwrap_err().to_string();
    assert!(
        e.contains("big.mcap") && e.contains("chunk") && e.contains("limit"),
        "{e}"
    );
}

/// One flipped bit in a chunk's zstd frame header (its content size) made
/// the crate allocate 6e18 bytes and abort; every flip of the frame's
/// first bytes is now an error (or, where the bit is not checked, a read).
#[test]
fn a_flipped_bit_in_a_zstd_frame_header_is_an_error_not_an_abort() {
    let good = recording_bytes();
    let (chunk, _) = *top_records(good).iter().find(|(_, op)| *op == 0x06).expect("a chunk");
    let frame = (chunk..good.len() - 4)
        .find(|&i| good[i..i + 4] == [0x28, 0xb5, 0x2f, 0xfd])
        .expect("a zstd frame in the chunk");
    let mut errors = 0;
    for at in frame + 4..frame + 16 {
        for bit in 0..8 {
            let mut bytes = good.clone();
            bytes[at] ^= 1 << bit;
            errors += read_messages(&bytes, "flip.mcap").is_err() as u32;
        }
    }
    assert!(errors > 48, "{errors} of 96 flips detected");
}

/// A damaged footer panicked inside the crate's linear reader (replay,
/// render and `kind: mcap`); now every reader returns an error.
#[test]
fn a_damaged_footer_is_an_error_not_a_panic() {
    let good = recording_bytes();
    let (footer, _) = *top_records(good).iter().find(|(_, op)| *op == 0x02).expect("a footer");
    let dir = temp("footer");
    for (k, damage) in [
        |b: &mut Vec<u8>, f: usize| b[f + 1] ^= 0x40,
        |b: &mut Vec<u8>, f: usize| b.truncate(f + 5),
        |b: &mut Vec<u8>, f: usize| b[f..f + 9].fill(0xff),
        |b: &mut Vec<u8>, f: usize| b[f + 9..f + 17].copy_from_slice(&u64::MAX.to_le_bytes()),
    ]
    .into_iter()
    .enumerate()
    {
        let mut bytes = good.clone();
        damage(&mut bytes, footer);
        let path = dir.join(format!("footer-{k}.mcap"));
        std::fs::write(&path, &bytes).unwrap();
        let r = harness_viz::read_recording(&path);
        // The summary offsets are not needed to read a file linearly.
        if k == 3 {
            r.unwrap();
            continue;
        }
        let e = r.map(|_| ()).unwrap_err().to_string();
        assert!(e.contains(&format!("footer-{k}.mcap")), "{e}");
        assert!(read_corpus(&path).is_err());
    }
}

/// /dev/zero as a recording or corpus is refused at once (a device).
#[test]
fn an_endless_file_as_mcap_fails_fast() {
    let zero = std::path::Path::new("/dev/zero");
    if !zero.exists() {
        return;
    }
    let started = std::time::Instant::now();
    let e = harness_viz::read_recording(zero).map(|_| ()).unwrap_err().to_string();
    assert!(e.contains("a device"), "{e}");
    assert!(read_corpus(zero).is_err());
    assert!(started.elapsed().as_secs() < 20, "{:?}", started.elapsed());
}
