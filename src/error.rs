//! The crate's error type, split by who is at fault (modelled on the `image` crate).
//!
//! Every variant displays as one line that starts with what went wrong and names the file
//! when there is one, so `main` can print it as is and scripts can grep it. Messages name
//! settings as `name` in backticks (`depth_scale_mm`, `folds`); each application shows
//! them its own way ([`Error::message_naming`]): the CLI as flags, the server as query
//! parameters.

use std::path::{Path, PathBuf};

/// Everything that can go wrong in clothsort, grouped by who has to act on it.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The file claims a supported format but its content is corrupt or truncated.
    #[error("cannot decode {}: {}", .path.display(), one_line(.reason))]
    Decoding {
        /// The file.
        path: PathBuf,
        /// What is wrong with its content.
        reason: String,
    },

    /// The file is well formed but uses a format, bit depth, dtype or layout we do not read.
    #[error("unsupported file {}: {}", .path.display(), one_line(.reason))]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// What it holds that we do not read, and what we expected.
        reason: String,
    },

    /// The input is larger than the configured limits allow (too many pixels, absurd sizes).
    #[error("limit exceeded: {}", one_line(.reason))]
    Limits {
        /// Which limit, the value found and the option that raises it.
        reason: String,
    },

    /// An option has a value that cannot work; the user has to change the command line.
    #[error("invalid parameter: {}", one_line(.reason))]
    Parameter {
        /// Which option, its value and what it must be.
        reason: String,
    },

    /// The input decodes fine but makes no sense for the method (all-invalid depth, mask of
    /// the wrong size, image smaller than a patch, no garment found).
    #[error("invalid input: {}", one_line(.reason))]
    Input {
        /// What is wrong, naming the file.
        reason: String,
    },

    /// The GPU failed, not the input: no adapter, a shader or pipeline it rejected, a lost
    /// device, a failed buffer map, a result that breaks the host's invariants, a buffer the
    /// device cannot hold. The operator has to act (a driver, another backend); `auto` falls
    /// back to the CPU on this error alone.
    #[error("GPU device error: {}", one_line(.reason))]
    Device {
        /// What the device did or lacks, naming the adapter when known.
        reason: String,
    },

    /// The operating system refused to open, read, write or rename a file.
    #[error("cannot access {}: {}", .path.display(), one_line(&.source.to_string()))]
    Io {
        /// The file or directory involved.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
}

/// The crate-wide result type.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// The message with every setting of `names` (setting, how the caller shows it) written
    /// the caller's way; other backticked words stay as they are.
    ///
    /// ```
    /// use clothsort::error::Error;
    /// let e = Error::parameter("`depth_scale_mm` must be positive, got `0`");
    /// let shown = e.message_naming(&[("depth_scale_mm", "--depth-scale")]);
    /// assert_eq!(shown, "invalid parameter: --depth-scale must be positive, got `0`");
    /// ```
    pub fn message_naming(&self, names: &[(&str, &str)]) -> String {
        let mut text = self.to_string();
        for (setting, shown) in names {
            text = text.replace(&format!("`{setting}`"), shown);
        }
        text
    }

    /// The process exit status for this error, by who must act: 2 for a usage problem (bad
    /// parameter), 3 for a GPU device fault (the machine's operator), 1 for everything else
    /// (the input's provider, or the file system).
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Parameter { .. } => 2,
            Error::Device { .. } => 3,
            _ => 1,
        }
    }

    /// The variant's name in lower case ("decoding", "unsupported", "limits", "parameter",
    /// "input", "device", "io"): the `kind` of `clothsort serve`'s error answers.
    pub fn kind(&self) -> &'static str {
        match self {
            Error::Decoding { .. } => "decoding",
            Error::Unsupported { .. } => "unsupported",
            Error::Limits { .. } => "limits",
            Error::Parameter { .. } => "parameter",
            Error::Input { .. } => "input",
            Error::Device { .. } => "device",
            Error::Io { .. } => "io",
        }
    }

    /// Names `path` in an [`Error::Input`] that came from processing that file's content.
    pub fn in_file(self, path: &Path) -> Self {
        match self {
            Error::Input { reason } => {
                Error::Input { reason: format!("{}: {reason}", path.display()) }
            }
            other => other,
        }
    }

    /// A corrupt or truncated `path`.
    pub fn decoding(path: &Path, reason: impl Into<String>) -> Self {
        Error::Decoding { path: path.to_path_buf(), reason: reason.into() }
    }

    /// A well-formed `path` in a variant we do not read.
    pub fn unsupported(path: &Path, reason: impl Into<String>) -> Self {
        Error::Unsupported { path: path.to_path_buf(), reason: reason.into() }
    }

    /// A size or count above the configured limit.
    pub fn limits(reason: impl Into<String>) -> Self {
        Error::Limits { reason: reason.into() }
    }

    /// An option value that cannot work.
    pub fn parameter(reason: impl Into<String>) -> Self {
        Error::Parameter { reason: reason.into() }
    }

    /// Semantically bad input.
    pub fn input(reason: impl Into<String>) -> Self {
        Error::Input { reason: reason.into() }
    }

    /// A GPU device fault.
    pub fn device(reason: impl Into<String>) -> Self {
        Error::Device { reason: reason.into() }
    }

    /// An operating-system failure on `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Error::Io { path: path.to_path_buf(), source }
    }
}

/// Folds line breaks into "; " so that every message stays on one line, whatever a
/// dependency put in its own error text.
fn one_line(text: &str) -> String {
    if !text.contains(['\n', '\r']) {
        return text.to_string();
    }
    text.split(['\n', '\r'])
        .map(str::trim)
        .filter(|part| !part.is_empty())
        .collect::<Vec<_>>()
        .join("; ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn display_is_one_line_and_names_the_file() {
        let e = Error::decoding(Path::new("tests/x.png"), "truncated PNG\n(unexpected end)");
        let text = e.to_string();
        assert_eq!(text, "cannot decode tests/x.png: truncated PNG; (unexpected end)");
        assert!(!text.contains('\n'));
    }

    #[test]
    fn io_error_names_the_path() {
        let source = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let e = Error::io(Path::new("a/b.npy"), source);
        assert_eq!(e.to_string(), "cannot access a/b.npy: no such file");
        assert!(std::error::Error::source(&e).is_some());
    }

    #[test]
    fn exit_codes_separate_usage_errors() {
        assert_eq!(Error::parameter("`scale` must be > 0").exit_code(), 2);
        assert_eq!(Error::input("no garment").exit_code(), 1);
        assert_eq!(Error::limits("too big").exit_code(), 1);
        assert_eq!(Error::unsupported(Path::new("a"), "b").exit_code(), 1);
    }
}
