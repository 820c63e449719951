//! Where a depth map or mask comes from: a file, or bytes already in memory (an upload),
//! under a name that messages quote and whose extension is checked like a file's.

use crate::error::{Error, Result};
use std::fs::File;
use std::io::{BufRead, BufReader, Cursor, Read, Seek, SeekFrom};
use std::path::Path;

/// A file to read, or its bytes.
///
/// ```
/// use clothsort::io::{read_depth_from, DepthReadOptions, Source};
/// let bytes = std::fs::read("tests/data/cloD01158.png")?;
/// let source = Source::Bytes { name: "upload.png".as_ref(), bytes: &bytes };
/// let depth = read_depth_from(&source, &DepthReadOptions::default())?;
/// assert_eq!((depth.width(), depth.height()), (640, 480));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Copy, Debug)]
pub enum Source<'a> {
    /// A file on disk.
    File(&'a Path),
    /// The content of a file, named `name` in messages and for its extension.
    Bytes { name: &'a Path, bytes: &'a [u8] },
}

impl<'a> Source<'a> {
    /// The name messages give: the path, or the name the bytes came with.
    pub fn name(&self) -> &'a Path {
        match *self {
            Source::File(path) => path,
            Source::Bytes { name, .. } => name,
        }
    }

    /// A buffered reader at the start, and the length in bytes.
    pub(crate) fn open(&self) -> Result<(Reader<'a>, u64)> {
        match *self {
            Source::File(path) => {
                let file = File::open(path).map_err(|e| Error::io(path, e))?;
                let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
                Ok((Reader::File(BufReader::new(file)), len))
            }
            Source::Bytes { bytes, .. } => {
                Ok((Reader::Bytes(Cursor::new(bytes)), bytes.len() as u64))
            }
        }
    }
}

/// A buffered, seekable reader over either kind of [`Source`].
pub(crate) enum Reader<'a> {
    File(BufReader<File>),
    Bytes(Cursor<&'a [u8]>),
}

impl Read for Reader<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        match self {
            Reader::File(r) => r.read(buf),
            Reader::Bytes(r) => r.read(buf),
        }
    }
}

impl BufRead for Reader<'_> {
    fn fill_buf(&mut self) -> std::io::Result<&[u8]> {
        match self {
            Reader::File(r) => r.fill_buf(),
            Reader::Bytes(r) => r.fill_buf(),
        }
    }

    fn consume(&mut self, amount: usize) {
        match self {
            Reader::File(r) => r.consume(amount),
            Reader::Bytes(r) => r.consume(amount),
        }
    }
}

impl Seek for Reader<'_> {
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        match self {
            Reader::File(r) => r.seek(to),
            Reader::Bytes(r) => r.seek(to),
        }
    }
}
