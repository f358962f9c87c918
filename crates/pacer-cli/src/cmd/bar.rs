//! The one progress bar of the CLI: it draws the [`pacer_core::Progress`] reports that library
//! work (training, baseline training, the benchmark) sends, in one style.

use indicatif::{ProgressBar, ProgressStyle};
use pacer_core::Progress;

/// An indicatif bar on stderr whose length, position and message follow the reports, and
/// which prints each report's kept line above itself. `unit` names what is counted.
pub struct Bar {
    bar: ProgressBar,
}

impl Bar {
    /// A bar counting `unit`s ("steps", "runs").
    pub fn new(unit: &str) -> Self {
        let bar = ProgressBar::new(0);
        let template = format!(
            "{{prefix}} {{elapsed_precise}} [{{bar:30}}] {{pos}}/{{len}} {unit}  {{msg}}  ETA {{eta}}"
        );
        bar.set_style(
            ProgressStyle::with_template(&template)
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        Bar { bar }
    }

    /// Shows one report.
    pub fn report(&self, p: &Progress<'_>) {
        if p.total > 0 {
            self.bar.set_length(p.total);
        }
        self.bar.set_position(p.done);
        self.bar.set_prefix(p.stage.to_owned());
        self.bar.set_message(p.note.to_owned());
        if let Some(line) = p.line {
            self.bar.println(line);
        }
    }

    /// Removes the bar from the terminal.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}
