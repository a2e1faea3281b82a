//! The sample index: a compact binary file of fixed-size [`SampleSpec`] records (34 bytes each),
//! written in a stream and read back by random access, so the paper's 29.4 M samples never
//! become patches in memory or on disk.
//!
//! Layout (little-endian): magic `MPSIDX01`, u32 format version, u32 record size, u64 record
//! count, u32 metadata length, metadata (UTF-8, e.g. JSON naming the scenes), then the records:
//! `scene u16, reference u16, source_count u8, label u8, sources [u16; 8], x f32, y f32, depth f32`.
//!
//! Contract of indices written by `mpsim prep` (see `crate::sampling`): records come in pairs,
//! record 2k is a positive (label 1) and 2k+1 its negative (label 0) at the same reference pixel
//! with the same views, so the count is even and a batch of whole pairs (e.g. shuffle pair
//! indices k, take records 2k and 2k+1) is exactly 50/50. Records are grouped by (scene,
//! reference), not shuffled: the trainer shuffles. The metadata is mpsim's `prep::IndexMetadata`
//! JSON (the scene list `scene` indexes, and the data section the index was made from).

use crate::atomic::temp_path;
use crate::sample::{MAX_SOURCES, SampleSpec};
use std::fs::File;
use std::io::{BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

const MAGIC: &[u8; 8] = b"MPSIDX01";
const VERSION: u32 = 1;
pub const RECORD_SIZE: usize = 2 + 2 + 1 + 1 + 2 * MAX_SOURCES + 4 * 3;
const COUNT_OFFSET: u64 = 8 + 4 + 4;

#[derive(Debug, thiserror::Error)]
pub enum IndexError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {msg}")]
    Format { path: PathBuf, msg: String },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> IndexError + '_ {
    move |source| IndexError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn encode(s: &SampleSpec, out: &mut [u8; RECORD_SIZE]) {
    out[0..2].copy_from_slice(&s.scene.to_le_bytes());
    out[2..4].copy_from_slice(&s.reference.to_le_bytes());
    out[4] = s.source_count;
    out[5] = s.label;
    for (i, v) in s.sources.iter().enumerate() {
        out[6 + 2 * i..8 + 2 * i].copy_from_slice(&v.to_le_bytes());
    }
    let o = 6 + 2 * MAX_SOURCES;
    out[o..o + 4].copy_from_slice(&s.x.to_le_bytes());
    out[o + 4..o + 8].copy_from_slice(&s.y.to_le_bytes());
    out[o + 8..o + 12].copy_from_slice(&s.depth.to_le_bytes());
}

fn decode(b: &[u8]) -> SampleSpec {
    let u16_at = |i: usize| u16::from_le_bytes([b[i], b[i + 1]]);
    let f32_at = |i: usize| f32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    let mut sources = [0u16; MAX_SOURCES];
    for (i, s) in sources.iter_mut().enumerate() {
        *s = u16_at(6 + 2 * i);
    }
    let o = 6 + 2 * MAX_SOURCES;
    SampleSpec {
        scene: u16_at(0),
        reference: u16_at(2),
        source_count: b[4],
        label: b[5],
        sources,
        x: f32_at(o),
        y: f32_at(o + 4),
        depth: f32_at(o + 8),
    }
}

/// Streams records into `PATH.tmp`; [`IndexWriter::finish`] fixes the count and renames the file
/// into place. Dropping an unfinished writer removes the temporary file.
pub struct IndexWriter {
    path: PathBuf,
    tmp: PathBuf,
    out: Option<BufWriter<File>>,
    count: u64,
}

impl IndexWriter {
    pub fn create(path: &Path, metadata: &str) -> Result<Self, IndexError> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        }
        let tmp = temp_path(path);
        let mut out = BufWriter::new(File::create(&tmp).map_err(io_err(&tmp))?);
        let mut header = Vec::new();
        header.extend_from_slice(MAGIC);
        header.extend_from_slice(&VERSION.to_le_bytes());
        header.extend_from_slice(&(RECORD_SIZE as u32).to_le_bytes());
        header.extend_from_slice(&0u64.to_le_bytes());
        header.extend_from_slice(&(metadata.len() as u32).to_le_bytes());
        header.extend_from_slice(metadata.as_bytes());
        out.write_all(&header).map_err(io_err(&tmp))?;
        Ok(IndexWriter {
            path: path.to_path_buf(),
            tmp,
            out: Some(out),
            count: 0,
        })
    }

    pub fn push(&mut self, sample: &SampleSpec) -> Result<(), IndexError> {
        let mut rec = [0u8; RECORD_SIZE];
        encode(sample, &mut rec);
        let out = self.out.as_mut().expect("IndexWriter used after finish");
        out.write_all(&rec).map_err(io_err(&self.tmp))?;
        self.count += 1;
        Ok(())
    }

    pub fn len(&self) -> u64 {
        self.count
    }

    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Writes the record count, syncs and renames into place. Returns the count.
    pub fn finish(mut self) -> Result<u64, IndexError> {
        let out = self.out.take().expect("IndexWriter finished twice");
        let mut file = out.into_inner().map_err(|e| IndexError::Io {
            path: self.tmp.clone(),
            source: e.into_error(),
        })?;
        file.seek(SeekFrom::Start(COUNT_OFFSET)).map_err(io_err(&self.tmp))?;
        file.write_all(&self.count.to_le_bytes()).map_err(io_err(&self.tmp))?;
        file.sync_all().map_err(io_err(&self.tmp))?;
        std::fs::rename(&self.tmp, &self.path).map_err(io_err(&self.path))?;
        Ok(self.count)
    }
}

impl Drop for IndexWriter {
    fn drop(&mut self) {
        if self.out.is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Random access to a finished index.
pub struct IndexReader {
    path: PathBuf,
    file: File,
    data_start: u64,
    count: u64,
    metadata: String,
}

impl IndexReader {
    pub fn open(path: &Path) -> Result<Self, IndexError> {
        let fmt = |msg: String| IndexError::Format {
            path: path.to_path_buf(),
            msg,
        };
        let mut file = File::open(path).map_err(io_err(path))?;
        let mut head = [0u8; 28];
        file.read_exact(&mut head)
            .map_err(|_| fmt("too short for a sample index header".into()))?;
        if &head[0..8] != MAGIC {
            return Err(fmt("not an mpsim sample index (bad magic)".into()));
        }
        let version = u32::from_le_bytes(head[8..12].try_into().unwrap_or_default());
        let record = u32::from_le_bytes(head[12..16].try_into().unwrap_or_default()) as usize;
        if version != VERSION || record != RECORD_SIZE {
            return Err(fmt(format!(
                "index version {version} / record size {record} not supported (expected {VERSION} / {RECORD_SIZE}); rerun `mpsim prep`"
            )));
        }
        let count = u64::from_le_bytes(head[16..24].try_into().unwrap_or_default());
        let meta_len = u32::from_le_bytes(head[24..28].try_into().unwrap_or_default()) as usize;
        let len = file.metadata().map_err(io_err(path))?.len();
        // The header's sizes are checked against the file before anything is allocated from them.
        if 28 + meta_len as u64 > len {
            return Err(fmt(format!(
                "header promises {meta_len} bytes of metadata, the file has {len} bytes in all (truncated?)"
            )));
        }
        let mut meta = vec![0u8; meta_len];
        file.read_exact(&mut meta)
            .map_err(|_| fmt("truncated metadata".into()))?;
        let metadata = String::from_utf8(meta).map_err(|_| fmt("metadata is not UTF-8".into()))?;
        let data_start = 28 + meta_len as u64;
        let expect = count
            .checked_mul(RECORD_SIZE as u64)
            .and_then(|b| b.checked_add(data_start))
            .ok_or_else(|| fmt(format!("header promises {count} records, more than any file holds")))?;
        if len != expect {
            return Err(fmt(format!(
                "file has {len} bytes, header promises {count} records = {expect} bytes (truncated or still being written?)"
            )));
        }
        Ok(IndexReader {
            path: path.to_path_buf(),
            file,
            data_start,
            count,
            metadata,
        })
    }

    pub fn len(&self) -> u64 {
        self.count
    }

    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    pub fn metadata(&self) -> &str {
        &self.metadata
    }

    /// Reads `n` consecutive records starting at `start`.
    pub fn read_range(&self, start: u64, n: usize) -> Result<Vec<SampleSpec>, IndexError> {
        if start.checked_add(n as u64).is_none_or(|end| end > self.count) {
            return Err(IndexError::Format {
                path: self.path.clone(),
                msg: format!(
                    "records {start}..{} out of range (index has {})",
                    start as u128 + n as u128,
                    self.count
                ),
            });
        }
        let mut buf = vec![0u8; n * RECORD_SIZE];
        read_at(&self.file, &mut buf, self.data_start + start * RECORD_SIZE as u64).map_err(io_err(&self.path))?;
        Ok(buf.chunks_exact(RECORD_SIZE).map(decode).collect())
    }

    pub fn get(&self, i: u64) -> Result<SampleSpec, IndexError> {
        Ok(self.read_range(i, 1)?[0])
    }
}

#[cfg(unix)]
fn read_at(file: &File, buf: &mut [u8], offset: u64) -> std::io::Result<()> {
    std::os::unix::fs::FileExt::read_exact_at(file, buf, offset)
}

#[cfg(not(unix))]
fn read_at(file: &File, buf: &mut [u8], offset: u64) -> std::io::Result<()> {
    let mut f = file.try_clone()?;
    f.seek(SeekFrom::Start(offset))?;
    f.read_exact(buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(i: u16) -> SampleSpec {
        let mut sources = [0u16; MAX_SOURCES];
        sources[..4].copy_from_slice(&[i, i + 1, i + 2, i + 3]);
        SampleSpec {
            scene: i % 3,
            reference: i,
            source_count: 4,
            sources,
            x: i as f32 + 0.5,
            y: 2.25,
            depth: 600.0 + i as f32,
            label: (i % 2) as u8,
        }
    }

    #[test]
    fn write_then_random_access_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.idx");
        let mut w = IndexWriter::create(&path, "{\"scenes\":[]}").unwrap();
        for i in 0..100 {
            w.push(&spec(i)).unwrap();
        }
        assert!(!path.exists(), "index must appear only when finished");
        assert_eq!(w.finish().unwrap(), 100);
        let r = IndexReader::open(&path).unwrap();
        assert_eq!((r.len(), r.metadata()), (100, "{\"scenes\":[]}"));
        assert_eq!(r.get(37).unwrap(), spec(37));
        assert_eq!(r.read_range(98, 2).unwrap(), vec![spec(98), spec(99)]);
        assert!(r.read_range(99, 2).is_err());
        assert_eq!(
            std::fs::metadata(&path).unwrap().len(),
            28 + 13 + 100 * RECORD_SIZE as u64
        );
    }

    #[test]
    fn unfinished_writer_leaves_nothing_and_truncation_is_detected() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.idx");
        {
            let mut w = IndexWriter::create(&path, "").unwrap();
            w.push(&spec(1)).unwrap();
        }
        assert!(!path.exists() && !temp_path(&path).exists());
        let mut w = IndexWriter::create(&path, "").unwrap();
        w.push(&spec(1)).unwrap();
        w.push(&spec(2)).unwrap();
        w.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 5]).unwrap();
        let e = IndexReader::open(&path).err().unwrap().to_string();
        assert!(e.contains("s.idx") && e.contains("truncated"), "{e}");
    }
}
