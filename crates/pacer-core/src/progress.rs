//! Progress of long library work (training, benchmark suites, baseline training). Libraries
//! report through a [`ProgressFn`]; only the binary turns reports into bars or log lines, so a
//! library never writes to the terminal itself.

/// One report: `done` of `total` units (steps, runs, examples) of a `stage`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress<'a> {
    /// What is being done: "phase 2", "seen / realistic", "margin ranking error: real".
    pub stage: &'a str,
    /// Units done so far.
    pub done: u64,
    /// Units in all; 0 while not known yet.
    pub total: u64,
    /// A figure of the moment shown beside the bar ("loss 0.6123"), or "".
    pub note: &'a str,
    /// A line worth keeping (a validation result), printed above the bar; `None` for most
    /// reports.
    pub line: Option<&'a str>,
}

impl<'a> Progress<'a> {
    /// A report without note or line.
    pub fn new(stage: &'a str, done: u64, total: u64) -> Self {
        Progress {
            stage,
            done,
            total,
            note: "",
            line: None,
        }
    }

    /// The same report with a note.
    pub fn with_note(self, note: &'a str) -> Self {
        Progress { note, ..self }
    }

    /// The same report with a line to keep.
    pub fn with_line(self, line: &'a str) -> Self {
        Progress {
            line: Some(line),
            ..self
        }
    }
}

/// Where reports go: `&mut |p: &Progress| ...`, or [`no_progress`].
pub type ProgressFn<'a> = dyn FnMut(&Progress<'_>) + 'a;

/// A sink that drops every report (tests, library callers without a terminal).
pub fn no_progress(_: &Progress<'_>) {}
