//! Errors in user files (configs, formations) that name the file, line and key.
//!
//! Every loader in the crate reports problems through [`SourceError`], so that
//! the CLI can print `FILE:LINE: key `K`: message` and exit with code 2.
//! Several problems found in one file are collected
//! and reported together (the vector-style "compile, don't just parse").

use std::fmt;
use std::ops::Range;

/// One problem at one place of one file.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceError {
    /// The file as the user named it (or `<embedded>/...` for built-in files).
    pub file: String,
    /// 1-based line; 0 when the problem has no single place (e.g. "no formations").
    pub line: usize,
    /// Dotted TOML key path, e.g. `parametric.x` or `keyframe[2].t`; empty if none.
    pub key: String,
    /// What is wrong, in words a user can act on.
    pub message: String,
}

impl fmt::Display for SourceError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self.line, self.key.is_empty()) {
            (0, true) => write!(f, "{}: {}", self.file, self.message),
            (0, false) => write!(f, "{}: key `{}`: {}", self.file, self.key, self.message),
            (l, true) => write!(f, "{}:{}: {}", self.file, l, self.message),
            (l, false) => write!(
                f,
                "{}:{}: key `{}`: {}",
                self.file, l, self.key, self.message
            ),
        }
    }
}

/// All problems found in one or more files.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct SourceErrors(pub Vec<SourceError>);

impl fmt::Display for SourceErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (n, e) in self.0.iter().enumerate() {
            if n > 0 {
                writeln!(f)?;
            }
            write!(f, "{e}")?;
        }
        Ok(())
    }
}

impl From<SourceError> for SourceErrors {
    fn from(e: SourceError) -> Self {
        SourceErrors(vec![e])
    }
}

impl SourceErrors {
    /// One error about a whole file (line 0, no key): it cannot be read,
    /// or a directory holds nothing to load.
    pub fn whole_file(file: impl Into<String>, message: impl Into<String>) -> SourceErrors {
        SourceErrors::from(SourceError {
            file: file.into(),
            line: 0,
            key: String::new(),
            message: message.into(),
        })
    }
}

/// A TOML document kept beside its parse so later (semantic) errors can be
/// pinned to a line.
pub struct Source<'a> {
    pub file: &'a str,
    pub text: &'a str,
}

impl<'a> Source<'a> {
    pub fn new(file: &'a str, text: &'a str) -> Self {
        Source { file, text }
    }

    /// 1-based line of a byte offset.
    pub fn line_of(&self, offset: usize) -> usize {
        let end = offset.min(self.text.len());
        self.text.as_bytes()[..end]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
            + 1
    }

    pub fn error(
        &self,
        span: Option<Range<usize>>,
        key: impl Into<String>,
        message: impl Into<String>,
    ) -> SourceError {
        SourceError {
            file: self.file.to_string(),
            line: span.map(|s| self.line_of(s.start)).unwrap_or(0),
            key: key.into(),
            message: message.into(),
        }
    }

    /// Turns a `toml` deserialisation error into a [`SourceError`].
    ///
    /// `toml` gives a span and a message but not the key path, so the key is
    /// recovered from the text: the nearest `[table]` header above the span
    /// plus the bare key on the span's line. For unknown-field errors the
    /// span covers the key itself, which gives the exact key.
    pub fn from_toml(&self, err: &toml::de::Error) -> SourceError {
        let message = err.message().trim().to_string();
        let Some(span) = err.span() else {
            return self.error(None, "", message);
        };
        let key = self.key_at(span.start);
        self.error(Some(span), key, message)
    }

    /// Best-effort dotted key path of the TOML entry containing `offset`.
    pub fn key_at(&self, offset: usize) -> String {
        let offset = offset.min(self.text.len());
        let line_start = self.text[..offset].rfind('\n').map(|p| p + 1).unwrap_or(0);
        let line_end = self.text[offset..]
            .find('\n')
            .map(|p| p + offset)
            .unwrap_or(self.text.len());
        let line = &self.text[line_start..line_end];
        let trimmed = line.trim_start();
        // A header line names a table itself.
        if let Some(h) = header_name(trimmed) {
            return h;
        }
        let bare = trimmed
            .split_once('=')
            .map(|(k, _)| k.trim().trim_matches('"').to_string())
            .unwrap_or_default();
        // Walk up to the table header in force at this line.
        let mut table = String::new();
        let mut array_index: std::collections::HashMap<String, usize> = Default::default();
        for l in self.text[..line_start].lines() {
            if let Some(h) = header_name(l.trim_start()) {
                if l.trim_start().starts_with("[[") {
                    let n = array_index.entry(h.clone()).or_insert(0);
                    table = format!("{h}[{}]", *n);
                    *n += 1;
                } else {
                    table = h;
                }
            }
        }
        match (table.is_empty(), bare.is_empty()) {
            (true, _) => bare,
            (false, true) => table,
            (false, false) => format!("{table}.{bare}"),
        }
    }
}

fn header_name(line: &str) -> Option<String> {
    let l = line.trim_end();
    let l = l.split('#').next().unwrap_or("").trim_end();
    if let Some(inner) = l.strip_prefix("[[").and_then(|r| r.strip_suffix("]]")) {
        return Some(inner.trim().to_string());
    }
    if let Some(inner) = l.strip_prefix('[').and_then(|r| r.strip_suffix(']')) {
        if !inner.contains('[') && !inner.contains(',') && !inner.contains('=') {
            return Some(inner.trim().to_string());
        }
    }
    None
}

impl Source<'_> {
    /// Span of `key = ...` inside `[table]` (or at top level for an empty
    /// table name), for errors found after deserialisation.
    pub fn span_of_key(&self, table: &str, key: &str) -> Option<Range<usize>> {
        // `name[k]` is the k-th `[[name]]` table of an array.
        let (table, nth) = match table.strip_suffix(']').and_then(|t| t.split_once('[')) {
            Some((t, k)) => (t, k.parse::<usize>().ok()),
            None => (table, None),
        };
        let mut current = String::new();
        let mut seen: Option<usize> = None;
        let mut offset = 0;
        for line in self.text.split_inclusive('\n') {
            let t = line.trim_start();
            if let Some(h) = header_name(t) {
                if h == table && t.starts_with("[[") {
                    seen = Some(seen.map_or(0, |k| k + 1));
                }
                current = h;
            } else if current == table && (nth.is_none() || nth == seen) {
                if let Some((k, _)) = t.split_once('=') {
                    if k.trim().trim_matches('"') == key {
                        let start = offset + (line.len() - t.len());
                        return Some(start..start + k.len());
                    }
                }
            }
            offset += line.len();
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_path_from_table_and_array_headers() {
        let text = "a = 1\n[sim]\ndt = 0.1\n[[keyframe]]\nt = 0\n[[keyframe]]\nt = 1\n";
        let s = Source::new("f.toml", text);
        assert_eq!(s.key_at(text.find("a =").unwrap()), "a");
        assert_eq!(s.key_at(text.find("dt").unwrap()), "sim.dt");
        assert_eq!(s.key_at(text.rfind("t = 1").unwrap()), "keyframe[1].t");
        assert_eq!(s.line_of(text.find("dt").unwrap()), 3);
        let t1 = s.span_of_key("keyframe[1]", "t").unwrap();
        assert_eq!(s.line_of(t1.start), 7);
        assert_eq!(s.line_of(s.span_of_key("keyframe", "t").unwrap().start), 5);
    }

    #[test]
    fn toml_unknown_key_names_line_and_key() {
        #[derive(serde::Deserialize, Debug)]
        #[serde(deny_unknown_fields)]
        #[allow(dead_code)]
        struct S {
            dt: f64,
        }
        #[derive(serde::Deserialize, Debug)]
        #[serde(deny_unknown_fields)]
        #[allow(dead_code)]
        struct Top {
            sim: S,
        }
        let text = "[sim]\ndt = 0.1\nbogus = 3\n";
        let err = toml::from_str::<Top>(text).unwrap_err();
        let e = Source::new("c.toml", text).from_toml(&err);
        assert_eq!(e.line, 3);
        assert_eq!(e.key, "sim.bogus");
        assert!(e.message.contains("unknown field"), "{}", e.message);
    }
}
