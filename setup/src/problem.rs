//! What is wrong with a set-up, and where in its file.

use std::path::Path;

/// A place in a file: 1-based line, and 1-based column counted in characters
/// (what an editor shows, also on a line with `°` or `·` before the value).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Location {
    /// Line, from 1.
    pub line: usize,
    /// Column in characters, from 1.
    pub column: usize,
}

impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:{}", self.line, self.column)
    }
}

/// One thing wrong with a config: where, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// Dotted field path, e.g. `control.gains.kv[1]`, `drives[0].counts_per_rev`.
    pub field: String,
    /// Where the field's value is written (or, for a field not written, the
    /// nearest table around it that is), when the problem is of a file.
    pub at: Option<Location>,
    /// What is wrong and what would work.
    pub message: String,
}

impl Problem {
    /// A problem of `field`, its place in the file found when the problems are
    /// reported ([`crate::Spans::refuse`]).
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Problem {
        Problem { field: field.into(), at: None, message: message.into() }
    }

    /// The line it is at, if it is in the file.
    pub fn line(&self) -> Option<usize> {
        self.at.map(|a| a.line)
    }
}

/// A config that cannot be used: all its problems, with the file they are in.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigError {
    /// The file (or `<embedded>`).
    pub origin: String,
    /// Every problem found.
    pub problems: Vec<Problem>,
}

impl ConfigError {
    /// One problem of the file as a whole (it cannot be read, or parsed).
    pub fn one(origin: &str, problem: Problem) -> ConfigError {
        ConfigError { origin: origin.to_string(), problems: vec![problem] }
    }
}

impl ConfigError {
    /// The first problem as one line, `file:line:column: field: message`, for a
    /// reader that stops at the first (the emulator's command line).
    pub fn first_line(&self) -> String {
        match self.problems.first() {
            Some(p) => match p.at {
                Some(at) => format!("{}:{at}: {}: {}", self.origin, p.field, p.message),
                None => format!("{}: {}: {}", self.origin, p.field, p.message),
            },
            None => format!("{}: no problem", self.origin),
        }
    }
}

impl std::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let n = self.problems.len();
        writeln!(f, "{}: {} problem{}", self.origin, n, if n == 1 { "" } else { "s" })?;
        for p in &self.problems {
            match p.at {
                Some(at) => writeln!(f, "  {}:{at}: {}: {}", self.origin, p.field, p.message)?,
                None => writeln!(f, "  {}: {}: {}", self.origin, p.field, p.message)?,
            }
        }
        Ok(())
    }
}

impl std::error::Error for ConfigError {}

/// The text of a config file, and its name for messages.
/// Push `field`'s problem, if it has one: the shape of every range check (a
/// field, and `Some(why)` when its value is out of range).
pub fn check(bad: &mut impl FnMut(String, String), field: impl Into<String>, problem: Option<String>) {
    if let Some(message) = problem {
        bad(field.into(), message);
    }
}

pub fn read_config(path: &Path) -> Result<(String, String), ConfigError> {
    let origin = path.display().to_string();
    let text =
        std::fs::read_to_string(path).map_err(|e| ConfigError::one(&origin, Problem::new("<file>", e.to_string())))?;
    Ok((text, origin))
}
