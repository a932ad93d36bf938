//! The `report.md` writer: a title, a preamble of facts (seed, versions, runtime), then
//! sections of text, tables and figures, in order.

use std::path::Path;

use crate::Result;

/// A markdown report under construction.
#[derive(Debug, Clone, Default)]
pub struct Report {
    title: String,
    facts: Vec<(String, String)>,
    body: String,
}

impl Report {
    /// An empty report with a title.
    pub fn new(title: &str) -> Report {
        Report {
            title: title.into(),
            ..Report::default()
        }
    }

    /// A fact for the preamble (`- **name**: value`).
    pub fn fact(&mut self, name: &str, value: impl std::fmt::Display) -> &mut Self {
        self.facts.push((name.into(), value.to_string()));
        self
    }

    /// A section heading.
    pub fn section(&mut self, title: &str) -> &mut Self {
        self.body.push_str(&format!("\n## {title}\n\n"));
        self
    }

    /// A paragraph or any markdown (a table).
    pub fn text(&mut self, md: &str) -> &mut Self {
        self.body.push_str(md.trim_end());
        self.body.push_str("\n\n");
        self
    }

    /// A figure: `path` relative to the report's folder, with a caption.
    pub fn figure(&mut self, path: &str, caption: &str) -> &mut Self {
        self.body
            .push_str(&format!("![{caption}]({path})\n\n*{caption}*\n\n"));
        self
    }

    /// The markdown.
    pub fn render(&self) -> String {
        let mut s = format!("# {}\n\n", self.title);
        for (k, v) in &self.facts {
            s.push_str(&format!("- **{k}**: {v}\n"));
        }
        s.push_str(&self.body);
        s
    }

    /// Writes the markdown to `path`.
    pub fn write(&self, path: &Path) -> Result<()> {
        crate::write_file(path, self.render())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_in_order() {
        let mut r = Report::new("Study");
        r.fact("seed", 7)
            .section("Table 2")
            .text("| a |\n|--|\n")
            .figure("fig/x.png", "a fan");
        let s = r.render();
        assert!(s.starts_with("# Study\n\n- **seed**: 7\n"));
        let (a, b) = (
            s.find("## Table 2").unwrap(),
            s.find("![a fan](fig/x.png)").unwrap(),
        );
        assert!(a < b);
    }
}
