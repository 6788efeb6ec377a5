//! A strict, bounded reader of the MCAP files harness itself writes (scene
//! corpora and episode recordings), used instead of the `mcap` crate's
//! readers. Those trust the file: a damaged footer panics inside the
//! crate's linear reader, and one flipped bit in a chunk's zstd frame
//! header (its content size) asks the allocator for exabytes, which aborts
//! the process (an abort cannot be caught, so `catch_unwind` around the
//! crate would not do). Here every length is checked
//! against the bytes that are really there, and against explicit limits,
//! before anything is allocated; chunks are decompressed into a buffer of
//! at most their declared size, and their CRC is checked when the writer
//! stored one. What it returns is what `mcap::MessageStream` returns for a
//! good file: every message with its channel's topic, in file order.
//!
//! The format (mcap.dev/spec): magic, records (`opcode: u8`, `length: u64`,
//! body), a footer record, magic. Messages sit in the data section, loose
//! or inside chunks (whose records use the same framing); channels are
//! defined before their first message.

use std::collections::BTreeMap;

/// The MCAP magic, at both ends of a file.
pub const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
/// The largest decompressed size of one chunk (harness writes 1 MiB chunks).
pub const MAX_CHUNK_BYTES: u64 = 256 << 20;
/// The most bytes all chunks of one file may decompress to.
pub const MAX_DECOMPRESSED_BYTES: u64 = 1 << 30;

const OP_FOOTER: u8 = 0x02;
const OP_CHANNEL: u8 = 0x04;
const OP_MESSAGE: u8 = 0x05;
const OP_CHUNK: u8 = 0x06;
const FOOTER_BODY_BYTES: u64 = 8 + 8 + 4;

/// One message: the topic of its channel, its log time and its data.
pub type RawMessage = (String, u64, Vec<u8>);

/// A little-endian cursor over a record body; every read is bounds-checked.
struct Body<'a> {
    b: &'a [u8],
    at: usize,
    /// What is being read, for messages ("chunk at byte 1234").
    what: &'a str,
}

impl<'a> Body<'a> {
    fn take(&mut self, n: u64) -> Result<&'a [u8], String> {
        let left = (self.b.len() - self.at) as u64;
        if n > left {
            return Err(format!(
                "{}: a field of {n} bytes runs past the record's end ({left} bytes left)",
                self.what
            ));
        }
        let s = &self.b[self.at..self.at + n as usize];
        self.at += n as usize;
        Ok(s)
    }

    fn u16(&mut self) -> Result<u16, String> {
        Ok(u16::from_le_bytes(self.take(2)?.try_into().unwrap_or_default()))
    }

    fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().unwrap_or_default()))
    }

    fn u64(&mut self) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap_or_default()))
    }

    fn string(&mut self) -> Result<String, String> {
        let n = self.u32()?;
        let s = self.take(n as u64)?;
        String::from_utf8(s.to_vec()).map_err(|_| format!("{}: a string is not UTF-8", self.what))
    }

    fn rest(&mut self) -> &'a [u8] {
        let s = &self.b[self.at..];
        self.at = self.b.len();
        s
    }
}

/// Splits `data` into (opcode, body, offset) records, checking each length
/// against what is left. `base` is the offset of `data` in the file (for
/// messages); `stop_at_footer` ends at the footer record and returns the
/// offset just after it.
fn records(data: &[u8], base: u64, stop_at_footer: bool) -> Result<(Vec<(u8, &[u8], u64)>, Option<usize>), String> {
    let mut out = Vec::new();
    let mut at = 0usize;
    while at < data.len() {
        let offset = base + at as u64;
        let left = data.len() - at;
        if left < 9 {
            return Err(format!(
                "record at byte {offset}: {left} bytes left, a record header needs 9"
            ));
        }
        let op = data[at];
        let len = u64::from_le_bytes(data[at + 1..at + 9].try_into().unwrap_or_default());
        let room = (left - 9) as u64;
        if len > room {
            return Err(format!(
                "record at byte {offset} (opcode {op:#04x}) claims {len} bytes, the file has {room} left: truncated or damaged"
            ));
        }
        let body = &data[at + 9..at + 9 + len as usize];
        at += 9 + len as usize;
        out.push((op, body, offset));
        if stop_at_footer && op == OP_FOOTER {
            if len != FOOTER_BODY_BYTES {
                return Err(format!(
                    "footer at byte {offset} has {len} bytes, expected {FOOTER_BODY_BYTES}"
                ));
            }
            return Ok((out, Some(at)));
        }
    }
    Ok((out, None))
}

/// The decompressed records of a chunk body, within the limits; `budget`
/// is what the file may still decompress to.
fn chunk_records(body: &[u8], offset: u64, budget: &mut u64) -> Result<Vec<u8>, String> {
    let what = format!("chunk at byte {offset}");
    let mut c = Body {
        b: body,
        at: 0,
        what: &what,
    };
    let _start = c.u64()?;
    let _end = c.u64()?;
    let size = c.u64()?;
    let crc = c.u32()?;
    let compression = c.string()?;
    let compressed_len = c.u64()?;
    let compressed = c.take(compressed_len)?;
    if size > MAX_CHUNK_BYTES {
        return Err(format!(
            "{what} declares {size} decompressed bytes, more than the {MAX_CHUNK_BYTES}-byte chunk limit: damaged"
        ));
    }
    if size > *budget {
        return Err(format!(
            "{what}: the file decompresses to more than the {MAX_DECOMPRESSED_BYTES}-byte limit"
        ));
    }
    *budget -= size;
    let data = match compression.as_str() {
        "" => {
            if compressed_len != size {
                return Err(format!(
                    "{what}: uncompressed chunk of {compressed_len} bytes declares {size}"
                ));
            }
            compressed.to_vec()
        }
        "zstd" => {
            // `decompress` never writes past `size`: a larger frame is an error.
            let d = zstd::bulk::decompress(compressed, size as usize)
                .map_err(|e| format!("{what}: zstd data does not decompress: {e}"))?;
            if d.len() as u64 != size {
                return Err(format!(
                    "{what}: decompressed to {} bytes, the chunk declares {size}",
                    d.len()
                ));
            }
            d
        }
        other => return Err(format!("{what}: unsupported compression `{other}`")),
    };
    if crc != 0 {
        let computed = crc32fast::hash(&data);
        if computed != crc {
            return Err(format!(
                "{what}: CRC {computed:#010x} of the decompressed records, {crc:#010x} stored: damaged"
            ));
        }
    }
    Ok(data)
}

/// Reads one record into `channels` / `out` (other opcodes are skipped).
fn record(
    op: u8,
    body: &[u8],
    offset: u64,
    channels: &mut BTreeMap<u16, String>,
    out: &mut Vec<RawMessage>,
) -> Result<(), String> {
    match op {
        OP_CHANNEL => {
            let what = format!("channel record at byte {offset}");
            let mut c = Body {
                b: body,
                at: 0,
                what: &what,
            };
            let id = c.u16()?;
            let _schema = c.u16()?;
            let topic = c.string()?;
            if let Some(prev) = channels.get(&id)
                && *prev != topic
            {
                return Err(format!("{what}: channel {id} redefined from `{prev}` to `{topic}`"));
            }
            channels.insert(id, topic);
        }
        OP_MESSAGE => {
            let what = format!("message record at byte {offset}");
            let mut c = Body {
                b: body,
                at: 0,
                what: &what,
            };
            let channel = c.u16()?;
            let _sequence = c.u32()?;
            let log_time = c.u64()?;
            let _publish_time = c.u64()?;
            let data = c.rest().to_vec();
            let topic = channels
                .get(&channel)
                .ok_or_else(|| format!("{what}: message on channel {channel}, which is not defined before it"))?;
            out.push((topic.clone(), log_time, data));
        }
        _ => {}
    }
    Ok(())
}

/// Every message of an MCAP file held in `bytes`, in file order, or why
/// the file is not a readable MCAP file. Never panics, never allocates
/// more than the file's size plus its chunks' declared (and limited)
/// decompressed sizes.
pub fn read_messages(bytes: &[u8]) -> Result<Vec<RawMessage>, String> {
    if bytes.len() < 2 * MAGIC.len() || !bytes.starts_with(MAGIC) {
        return Err("does not start with the MCAP magic".into());
    }
    let (top, end) = records(&bytes[MAGIC.len()..], MAGIC.len() as u64, true)?;
    let end = end
        .map(|e| e + MAGIC.len())
        .ok_or("no footer record: truncated (a writer killed before it finished?)")?;
    if &bytes[end..] != MAGIC.as_slice() {
        return Err(format!(
            "{} bytes after the footer instead of the closing magic: truncated or damaged",
            bytes.len() - end
        ));
    }
    let mut channels = BTreeMap::new();
    let mut out = Vec::new();
    let mut budget = MAX_DECOMPRESSED_BYTES;
    for (op, body, offset) in top {
        if op == OP_CHUNK {
            let data = chunk_records(body, offset, &mut budget)?;
            // Offsets inside a chunk are of its decompressed records.
            let (inner, _) = records(&data, 0, false).map_err(|e| format!("in the chunk at byte {offset}: {e}"))?;
            for (op, body, inner_offset) in inner {
                record(op, body, inner_offset, &mut channels, &mut out)
                    .map_err(|e| format!("in the chunk at byte {offset}: {e}"))?;
            }
        } else {
            record(op, body, offset, &mut channels, &mut out)?;
        }
    }
    Ok(out)
}
