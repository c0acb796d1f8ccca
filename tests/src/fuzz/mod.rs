//! A fuzz harness for every parser of the workspace, over whole files: valid files mutated
//! ([`mutate`]) are written to a scratch folder and read back with the parser's own file reader.
//! Every input must end in `Ok` or in an error that names the file; a panic is a failure.
//!
//! `tests/tests/fuzz.rs` runs a bounded number of inputs per parser (`PROPTEST_CASES`, 256 by
//! default); `cargo run --release -p tests --example fuzz` runs a long campaign and reports
//! panics, aborts, hangs and peak memory.

mod mutate;
mod targets;

use std::path::{Path, PathBuf};

use proptest::strategy::BoxedStrategy;

pub use targets::targets;

/// One parser under test.
pub struct Target {
    /// Short name, for reports and `--target`.
    pub name: &'static str,
    /// Where the input is written, relative to the scratch folder.
    file: &'static str,
    /// What a refusal must name.
    names: Naming,
    /// Writes what the parser reads beside the input, once per scratch folder.
    setup: fn(&Path),
    /// Valid files to mutate.
    seeds: fn() -> Vec<Vec<u8>>,
    /// Reads the input file; the error as the tools print it.
    parse: fn(&Path) -> Result<(), String>,
}

/// What an error must name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Naming {
    /// The input file.
    File,
    /// A file of the target's fixture (the first folder of [`Target::file`]): a whole data set
    /// read with the input in it may be refused for a file that the input contradicts.
    Fixture,
    /// Nothing: the parser gets bytes, and its callers add the file.
    Nothing,
}

impl Target {
    /// The inputs to try: mutated seeds, and some random bytes.
    pub fn inputs(&self) -> BoxedStrategy<Vec<u8>> {
        mutate::inputs((self.seeds)())
    }

    /// Writes `input` to this target's file in `scratch` and parses it. `Err` describes a
    /// refusal that does not say where the problem is. A panic propagates.
    pub fn check(&self, scratch: &Scratch, input: &[u8]) -> Result<(), String> {
        let path = scratch.dir.join(self.file);
        std::fs::write(&path, input).map_err(|e| format!("{}: {e}", path.display()))?;
        let Err(message) = (self.parse)(&path) else {
            return Ok(());
        };
        let must_name = match self.names {
            Naming::File => path.clone(),
            Naming::Fixture => Path::new(self.file)
                .components()
                .next()
                .map_or_else(|| scratch.dir.clone(), |c| scratch.dir.join(c)),
            Naming::Nothing => return Ok(()),
        };
        if message.contains(&must_name.display().to_string()) {
            Ok(())
        } else {
            Err(format!(
                "{}: the error does not name {}: {message}",
                self.name,
                must_name.display()
            ))
        }
    }
}

/// A scratch folder holding every target's fixture; one per thread or process.
pub struct Scratch {
    dir: PathBuf,
    _keep: tempfile::TempDir,
}

impl Scratch {
    /// A fresh folder with every target's fixture written.
    pub fn new() -> std::io::Result<Self> {
        let keep = tempfile::tempdir()?;
        let dir = keep.path().to_path_buf();
        for target in targets() {
            if let Some(parent) = dir.join(target.file).parent() {
                std::fs::create_dir_all(parent)?;
            }
            (target.setup)(&dir);
        }
        Ok(Self { dir, _keep: keep })
    }
}
