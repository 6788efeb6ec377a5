//! TFRecord framing without TensorFlow: the container WOMD ships its
//! `Scenario` protos in. A file is a sequence of records, each
//! `u64le length | u32le masked_crc32c(length bytes) | data | u32le
//! masked_crc32c(data)`, with CRC-32C (Castagnoli) masked as TensorFlow
//! does. This module owns the framing only: [`RecordReader`] streams one
//! record at a time from any `BufRead` (a file of hundreds of scenes never
//! loads whole), verifying both CRCs, and [`write_record`] frames a payload.
//! What the payload means is `womd_tfrecord`'s business.
//!
//! Bad input is an error, never a panic or a huge allocation: a length is
//! only trusted after its CRC matched, is capped at [`MAX_RECORD_BYTES`],
//! and, when the reader knows how many bytes are left (a file), a record
//! that runs past the end is reported as truncated before anything is read.
//! Every error names the record's index and byte offset; after a framing
//! error the stream is out of step, so the reader ends.

use std::io::{self, BufRead, Read, Write};

/// Bytes before a record's data: the length and its CRC.
pub const HEADER_BYTES: u64 = 12;
/// Bytes after a record's data: the data CRC.
pub const FOOTER_BYTES: u64 = 4;
/// The largest record accepted, bytes. WOMD scenarios are a few MB (tens
/// with the optional lidar fields); a larger length is corruption or a
/// hostile file, and is refused before any allocation.
pub const MAX_RECORD_BYTES: u64 = 1 << 30;

/// TensorFlow's CRC mask (so that CRCs of data containing CRCs stay strong).
const MASK_DELTA: u32 = 0xA282_EAD8;

/// The masked CRC-32C TFRecord stores.
pub fn masked_crc32c(bytes: &[u8]) -> u32 {
    let crc = crc32c::crc32c(bytes);
    crc.rotate_right(15).wrapping_add(MASK_DELTA)
}

/// Writes one record: header, `data`, footer.
pub fn write_record<W: Write>(out: &mut W, data: &[u8]) -> io::Result<()> {
    let length = (data.len() as u64).to_le_bytes();
    out.write_all(&length)?;
    out.write_all(&masked_crc32c(&length).to_le_bytes())?;
    out.write_all(data)?;
    out.write_all(&masked_crc32c(data).to_le_bytes())
}

/// Bytes of the record holding `data_len` bytes of data.
pub fn framed_len(data_len: u64) -> u64 {
    HEADER_BYTES + data_len + FOOTER_BYTES
}

/// The part of a record a problem is in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RecordPart {
    /// The length and its CRC.
    Header,
    Data,
    /// The data CRC.
    Footer,
}

impl std::fmt::Display for RecordPart {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            RecordPart::Header => "length header",
            RecordPart::Data => "data",
            RecordPart::Footer => "data CRC footer",
        })
    }
}

/// What is wrong with a record's framing.
#[derive(Debug, thiserror::Error)]
pub enum FrameProblem {
    #[error("cannot read: {0}")]
    Io(#[source] io::Error),
    /// The stream ends inside the record.
    #[error("truncated in the {part}: {missing} more byte(s) needed")]
    Truncated { part: RecordPart, missing: u64 },
    #[error("length CRC mismatch (stored {stored:#010x}, computed {computed:#010x})")]
    LengthCrc { stored: u32, computed: u32 },
    #[error("data CRC mismatch (stored {stored:#010x}, computed {computed:#010x})")]
    DataCrc { stored: u32, computed: u32 },
    /// A length with a valid CRC but beyond any plausible record.
    #[error("record length {length} exceeds the {limit}-byte limit")]
    TooLong { length: u64, limit: u64 },
}

/// A framing problem at one record.
#[derive(Debug, thiserror::Error)]
#[error("record {index} at byte {offset}: {problem}")]
pub struct FrameError {
    /// Position of the record in the stream (0-based).
    pub index: u64,
    /// Byte offset of the record's header.
    pub offset: u64,
    pub problem: FrameProblem,
}

/// One record's data and where it starts.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Record {
    pub index: u64,
    /// Byte offset of the record's header (seek here to read it again).
    pub offset: u64,
    pub data: Vec<u8>,
}

/// Streams the records of a TFRecord stream, one at a time.
pub struct RecordReader<R> {
    inner: R,
    /// Offset and index of the next record.
    offset: u64,
    index: u64,
    /// Bytes left in the stream from `offset`, when known (a file's size).
    remaining: Option<u64>,
    done: bool,
}

impl<R: BufRead> RecordReader<R> {
    /// A reader at the start of `inner`, whose size is unknown.
    pub fn new(inner: R) -> Self {
        Self {
            inner,
            offset: 0,
            index: 0,
            remaining: None,
            done: false,
        }
    }

    /// Resumes numbering at a record found earlier (after seeking `inner`
    /// to `offset`), so errors name the record's place in the whole file.
    pub fn starting_at(mut self, offset: u64, index: u64) -> Self {
        self.offset = offset;
        self.index = index;
        self
    }

    /// Declares how many bytes the stream holds from the current offset on,
    /// so a record claiming more is truncated without reading it.
    pub fn with_remaining(mut self, bytes: u64) -> Self {
        self.remaining = Some(bytes);
        self
    }

    /// Offset of the next record (the stream's length after the last one).
    pub fn offset(&self) -> u64 {
        self.offset
    }

    fn fail(&mut self, problem: FrameProblem) -> Option<Result<Record, FrameError>> {
        self.done = true;
        Some(Err(FrameError {
            index: self.index,
            offset: self.offset,
            problem,
        }))
    }

    fn read_one(&mut self) -> Result<Option<Record>, FrameProblem> {
        let mut header = [0u8; HEADER_BYTES as usize];
        let got = read_up_to(&mut self.inner, &mut header).map_err(FrameProblem::Io)?;
        if got == 0 {
            return Ok(None);
        }
        if got < header.len() {
            return Err(FrameProblem::Truncated {
                part: RecordPart::Header,
                missing: (header.len() - got) as u64,
            });
        }
        let (length_bytes, crc_bytes) = header.split_at(8);
        let stored = u32::from_le_bytes(crc_bytes.try_into().unwrap_or_default());
        let computed = masked_crc32c(length_bytes);
        if stored != computed {
            return Err(FrameProblem::LengthCrc { stored, computed });
        }
        let length = u64::from_le_bytes(length_bytes.try_into().unwrap_or_default());
        if length > MAX_RECORD_BYTES {
            return Err(FrameProblem::TooLong {
                length,
                limit: MAX_RECORD_BYTES,
            });
        }
        if let Some(remaining) = self.remaining {
            let left = remaining.saturating_sub(HEADER_BYTES);
            if length > left {
                return Err(FrameProblem::Truncated {
                    part: RecordPart::Data,
                    missing: length - left,
                });
            }
            if length + FOOTER_BYTES > left {
                return Err(FrameProblem::Truncated {
                    part: RecordPart::Footer,
                    missing: length + FOOTER_BYTES - left,
                });
            }
        }
        // Reserve only what the file is known to hold (or a modest amount):
        // `read_to_end` grows with the bytes that actually arrive.
        let reserve = if self.remaining.is_some() {
            length
        } else {
            length.min(1 << 20)
        };
        let mut data = Vec::with_capacity(reserve as usize);
        let got = (&mut self.inner)
            .take(length)
            .read_to_end(&mut data)
            .map_err(FrameProblem::Io)? as u64;
        if got < length {
            return Err(FrameProblem::Truncated {
                part: RecordPart::Data,
                missing: length - got,
            });
        }
        let mut footer = [0u8; FOOTER_BYTES as usize];
        let got = read_up_to(&mut self.inner, &mut footer).map_err(FrameProblem::Io)?;
        if got < footer.len() {
            return Err(FrameProblem::Truncated {
                part: RecordPart::Footer,
                missing: (footer.len() - got) as u64,
            });
        }
        let stored = u32::from_le_bytes(footer);
        let computed = masked_crc32c(&data);
        if stored != computed {
            return Err(FrameProblem::DataCrc { stored, computed });
        }
        Ok(Some(Record {
            index: self.index,
            offset: self.offset,
            data,
        }))
    }
}

impl<R: BufRead> Iterator for RecordReader<R> {
    type Item = Result<Record, FrameError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        match self.read_one() {
            Ok(None) => {
                self.done = true;
                None
            }
            Ok(Some(record)) => {
                let size = framed_len(record.data.len() as u64);
                self.offset += size;
                self.index += 1;
                if let Some(r) = &mut self.remaining {
                    *r = r.saturating_sub(size);
                }
                Some(Ok(record))
            }
            Err(problem) => self.fail(problem),
        }
    }
}

/// Fills `buf` as far as the stream allows; returns the bytes read (less
/// than `buf.len()` only at the end of the stream).
fn read_up_to<R: Read>(inner: &mut R, buf: &mut [u8]) -> io::Result<usize> {
    let mut filled = 0;
    while filled < buf.len() {
        match inner.read(&mut buf[filled..]) {
            Ok(0) => break,
            Ok(n) => filled += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(filled)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn framed(payloads: &[&[u8]]) -> Vec<u8> {
        let mut out = Vec::new();
        for p in payloads {
            write_record(&mut out, p).unwrap();
        }
        out
    }

    fn read_all(bytes: &[u8], known_size: bool) -> Vec<Result<Record, FrameError>> {
        let reader = RecordReader::new(bytes);
        let reader = if known_size {
            reader.with_remaining(bytes.len() as u64)
        } else {
            reader
        };
        reader.collect()
    }

    fn only_error(bytes: &[u8], known_size: bool) -> FrameError {
        let mut items = read_all(bytes, known_size);
        let last = items.pop().expect("an item");
        assert!(items.iter().all(Result::is_ok));
        last.expect_err("an error")
    }

    #[test]
    fn crc32c_matches_the_standard_test_vectors() {
        // RFC 3720 B.4 and the common check value.
        assert_eq!(crc32c::crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c::crc32c(&[0u8; 32]), 0x8A91_36AA);
        assert_eq!(crc32c::crc32c(&[0xFFu8; 32]), 0x62A8_AB43);
        let ascending: Vec<u8> = (0..32).collect();
        assert_eq!(crc32c::crc32c(&ascending), 0x46DD_794E);
        // The mask: ((c >> 15) | (c << 17)) + 0xA282EAD8.
        let c = crc32c::crc32c(b"123456789");
        assert_eq!(
            masked_crc32c(b"123456789"),
            ((c >> 15) | (c << 17)).wrapping_add(0xA282_EAD8)
        );
    }

    #[test]
    fn records_round_trip_with_offsets() {
        let bytes = framed(&[b"first", b"", b"third record"]);
        let records: Vec<Record> = read_all(&bytes, true).into_iter().map(Result::unwrap).collect();
        assert_eq!(records.len(), 3);
        assert_eq!(records[0].data, b"first");
        assert_eq!(records[1].data, b"");
        assert_eq!(records[2].data, b"third record");
        assert_eq!(records[0].offset, 0);
        assert_eq!(records[1].offset, framed_len(5));
        assert_eq!(records[2].offset, framed_len(5) + framed_len(0));
        assert_eq!(records[2].index, 2);
        assert!(read_all(&[], true).is_empty());
    }

    #[test]
    fn corrupt_length_crc_is_reported_at_its_record() {
        let mut bytes = framed(&[b"ok", b"second"]);
        let second = framed_len(2) as usize;
        bytes[second + 9] ^= 0x40;
        let e = only_error(&bytes, true);
        assert!(matches!(e.problem, FrameProblem::LengthCrc { .. }), "{e}");
        assert_eq!((e.index, e.offset), (1, second as u64));
        assert!(e.to_string().contains("record 1 at byte 18"), "{e}");
    }

    #[test]
    fn corrupt_length_is_caught_by_the_length_crc() {
        let mut bytes = framed(&[b"payload"]);
        bytes[0] ^= 0x01;
        assert!(matches!(
            only_error(&bytes, true).problem,
            FrameProblem::LengthCrc { .. }
        ));
    }

    #[test]
    fn corrupt_data_and_data_crc_are_reported() {
        let mut bytes = framed(&[b"payload"]);
        bytes[12 + 3] ^= 0x10;
        assert!(matches!(only_error(&bytes, true).problem, FrameProblem::DataCrc { .. }));
        let mut bytes = framed(&[b"payload"]);
        let last = bytes.len() - 1;
        bytes[last] ^= 0x10;
        assert!(matches!(
            only_error(&bytes, false).problem,
            FrameProblem::DataCrc { .. }
        ));
    }

    #[test]
    fn truncation_is_reported_in_each_part() {
        let bytes = framed(&[b"0123456789"]);
        for known_size in [true, false] {
            for (cut, part) in [
                (5, RecordPart::Header),
                (11, RecordPart::Header),
                (12, RecordPart::Data),
                (17, RecordPart::Data),
                (22, RecordPart::Footer),
                (25, RecordPart::Footer),
            ] {
                let e = only_error(&bytes[..cut], known_size);
                match e.problem {
                    FrameProblem::Truncated { part: p, missing } => {
                        assert_eq!(p, part, "cut {cut}, known size {known_size}");
                        assert!(missing > 0);
                    }
                    other => panic!("cut {cut}: {other}"),
                }
                assert_eq!(e.offset, 0);
            }
        }
    }

    #[test]
    fn absurd_lengths_are_refused_without_allocating() {
        for length in [MAX_RECORD_BYTES + 1, u64::MAX, 1 << 40] {
            let mut bytes = length.to_le_bytes().to_vec();
            bytes.extend(masked_crc32c(&bytes.clone()).to_le_bytes());
            bytes.extend(b"tiny");
            for known_size in [true, false] {
                let e = only_error(&bytes, known_size);
                assert!(matches!(e.problem, FrameProblem::TooLong { .. }), "{e}");
            }
        }
        // Under the cap but beyond the file: truncated, known before reading.
        let length: u64 = 500 << 20;
        let mut bytes = length.to_le_bytes().to_vec();
        bytes.extend(masked_crc32c(&bytes.clone()).to_le_bytes());
        bytes.extend(b"tiny");
        let e = only_error(&bytes, true);
        assert!(
            matches!(e.problem, FrameProblem::Truncated { part: RecordPart::Data, missing } if missing == length - 4),
            "{e}"
        );
        // Unknown size: read what is there, then truncated (no 500 MB buffer).
        let e = only_error(&bytes, false);
        assert!(
            matches!(
                e.problem,
                FrameProblem::Truncated {
                    part: RecordPart::Data,
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn the_reader_stops_after_a_framing_error() {
        let mut bytes = framed(&[b"a", b"b", b"c"]);
        bytes[framed_len(1) as usize + 12] ^= 1; // data of record 1
        let items = read_all(&bytes, true);
        assert_eq!(items.len(), 2);
        assert!(items[0].is_ok() && items[1].is_err());
    }

    #[test]
    fn resumed_readers_number_records_from_their_start() {
        let bytes = framed(&[b"a", b"bb"]);
        let at = framed_len(1);
        let record = RecordReader::new(&bytes[at as usize..])
            .starting_at(at, 1)
            .with_remaining(bytes.len() as u64 - at)
            .next()
            .unwrap()
            .unwrap();
        assert_eq!(
            (record.index, record.offset, record.data.as_slice()),
            (1, at, &b"bb"[..])
        );
    }
}
