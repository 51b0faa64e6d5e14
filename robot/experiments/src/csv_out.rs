//! The experiments' CSV files, written with the `csv` crate: one header,
//! then one record per row, fields already formatted to the precision each
//! file has always had (quoted only where a field needs it).

use std::fs::File;
use std::path::{Path, PathBuf};

use crate::error::{During, Result};

/// A CSV file being written.
pub struct CsvFile {
    w: csv::Writer<File>,
    path: PathBuf,
}

impl CsvFile {
    /// Creates `path` and writes its header.
    pub fn create(path: &Path, header: &[&str]) -> Result<Self> {
        let w = csv::WriterBuilder::new()
            .terminator(csv::Terminator::Any(b'\n'))
            .from_path(path)
            .during(|| format!("creating {}", path.display()))?;
        let mut f = Self {
            w,
            path: path.to_path_buf(),
        };
        f.row(header)?;
        Ok(f)
    }

    /// Writes one record.
    pub fn row<I, S>(&mut self, fields: I) -> Result<()>
    where
        I: IntoIterator<Item = S>,
        S: AsRef<[u8]>,
    {
        self.w
            .write_record(fields)
            .during(|| format!("writing {}", self.path.display()))
    }

    /// Flushes the file to disk.
    pub fn finish(mut self) -> Result<()> {
        self.w
            .flush()
            .during(|| format!("writing {}", self.path.display()))
    }
}
