//! One chunk's records, decompressed within a bound and checked against the
//! chunk's CRC before any of them is used.
//!
//! A chunk's CRC covers its records uncompressed, so nothing in a chunk can be
//! trusted until all of it has been decompressed: a damaged compressed stream can
//! decode to records that parse (a changed number in a JSON message) or to record
//! lengths of exabytes. The output is bounded by [`MAX_CHUNK_BYTES`] whatever the
//! header claims.

use super::records::ChunkHeader;

/// The most a chunk may hold uncompressed: 64 times the writer's 256 KiB chunks,
/// and far below what a damaged length field can claim.
pub const MAX_CHUNK_BYTES: u64 = 16 << 20;

/// The magic number every zstd frame starts with. Checked before the decoder
/// sees the data, so that a damaged one is not taken for a legacy zstd format.
const ZSTD_MAGIC: [u8; 4] = [0x28, 0xB5, 0x2F, 0xFD];

/// Decompresses chunks, reusing its context and buffer from one chunk to the next.
#[derive(Default)]
pub struct Decoder {
    zstd: Option<zstd::bulk::Decompressor<'static>>,
    buf: Vec<u8>,
}

/// A chunk whose records matched its CRC.
pub struct Verified<'a> {
    /// The records, uncompressed.
    pub records: &'a [u8],
    /// False when the header's uncompressed size disagrees with what the verified
    /// data decompressed to (the size field is damaged, the records are not).
    pub size_matches: bool,
}

impl Decoder {
    /// The records of the chunk with header `h` and compressed bytes `data`, once
    /// they match the CRC; otherwise why not.
    pub fn decode<'s>(&'s mut self, h: &ChunkHeader, data: &'s [u8]) -> Result<Verified<'s>, String> {
        if h.crc == 0 {
            return Err("no CRC: its records cannot be verified".into());
        }
        let records: &[u8] = match h.compression {
            "" => data,
            "zstd" => {
                if !data.starts_with(&ZSTD_MAGIC) {
                    return Err("its data is not a zstd frame".into());
                }
                let zstd = match &mut self.zstd {
                    Some(z) => z,
                    none => none.insert(zstd::bulk::Decompressor::new().map_err(|e| format!("zstd: {e}"))?),
                };
                self.buf.clear();
                self.buf.reserve_exact(h.uncompressed_size.min(MAX_CHUNK_BYTES) as usize);
                zstd.decompress_to_buffer(data, &mut self.buf)
                    .map_err(|e| format!("does not decompress (zstd: {e})"))?;
                &self.buf
            }
            other => return Err(format!("unknown compression `{}`", other.escape_debug())),
        };
        let computed = crc32fast::hash(records);
        if computed != h.crc {
            return Err(format!("CRC mismatch (stored {:08x}, computed {computed:08x})", h.crc));
        }
        Ok(Verified { records, size_matches: records.len() as u64 == h.uncompressed_size })
    }
}
