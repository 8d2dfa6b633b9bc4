//! The report's Markdown as one self-contained HTML page: tables, headings, links, emphasis, and
//! the pictures inlined as data URIs (viewable offline, no server).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use base64::Engine;

/// The report being written: its Markdown and its pictures.
pub(crate) struct Report {
    pub md: String,
    /// (caption, file) of each picture, in order.
    pub pictures: Vec<(String, PathBuf)>,
}

/// A path relative to the report's folder (links work when the folder moves).
pub(crate) fn relative(dir: &Path, path: &str) -> String {
    Path::new(path).strip_prefix(dir).map(|p| p.display().to_string()).unwrap_or_else(|_| path.to_string())
}

/// The Markdown as a self-contained HTML page: tables, headings, links, the pictures inlined.
pub(crate) fn html(report: &Report, dir: &Path) -> String {
    let escape = |s: &str| s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;");
    let inline = |text: &str| -> String {
        let mut t = escape(text);
        // [label](href) links, **bold**, *italic*, `code`.
        let link = regex_lite_links(&t);
        t = link;
        for (mark, tag) in [("**", "b"), ("*", "i"), ("`", "code")] {
            let mut out = String::new();
            let mut open = false;
            for (i, part) in t.split(mark).enumerate() {
                if i > 0 {
                    out += &format!("<{}{tag}>", if open { "/" } else { "" });
                    open = !open;
                }
                out += part;
            }
            if open {
                out += &format!("</{tag}>");
            }
            t = out;
        }
        t
    };
    let mut body = String::new();
    let mut in_table = false;
    let pictures: BTreeMap<String, &PathBuf> = report.pictures.iter().map(|(_, f)| (relative(dir, &f.display().to_string()), f)).collect();
    for line in report.md.lines() {
        if line.starts_with('|') {
            if line.starts_with("|---") {
                continue;
            }
            let cells: Vec<&str> = line.trim_matches('|').split('|').map(str::trim).collect();
            let tag = if !in_table { "th" } else { "td" };
            if !in_table {
                body += "<table>\n";
                in_table = true;
            }
            body += "<tr>";
            for c in cells {
                body += &format!("<{tag}>{}</{tag}>", inline(c));
            }
            body += "</tr>\n";
            continue;
        }
        if in_table {
            body += "</table>\n";
            in_table = false;
        }
        if let Some(h) = line.strip_prefix("## ") {
            body += &format!("<h2>{}</h2>\n", inline(h));
        } else if let Some(h) = line.strip_prefix("# ") {
            body += &format!("<h1>{}</h1>\n", inline(h));
        } else if let Some(rest) = line.strip_prefix("![") {
            let src = rest.rsplit_once("](").map(|(_, s)| s.trim_end_matches(')')).unwrap_or("");
            let data = pictures.get(src).and_then(|f| std::fs::read(f).ok());
            let mime = if src.ends_with(".gif") { "image/gif" } else { "image/png" };
            if let Some(bytes) = data {
                body += &format!("<p><img src=\"data:{mime};base64,{}\"></p>\n", base64::engine::general_purpose::STANDARD.encode(bytes));
            }
        } else if let Some(item) = line.strip_prefix("- ") {
            body += &format!("<li>{}</li>\n", inline(item));
        } else if !line.trim().is_empty() {
            body += &format!("<p>{}</p>\n", inline(line));
        }
    }
    if in_table {
        body += "</table>\n";
    }
    format!(
        "<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>Table I, reproduced</title><style>\
         body{{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em}}table{{border-collapse:collapse;margin:1em 0}}\
         td,th{{border:1px solid #bbb;padding:4px 8px;font-size:14px}}th{{background:#eee}}img{{max-width:100%}}code{{background:#f4f4f4}}\
         </style></head><body>\n{body}</body></html>\n"
    )
}

/// `[label](href)` → `<a href="href">label</a>` (hrefs are the report's relative paths).
fn regex_lite_links(text: &str) -> String {
    let mut out = String::new();
    let mut rest = text;
    while let Some(start) = rest.find('[') {
        let Some(mid) = rest[start..].find("](").map(|m| start + m) else { break };
        let Some(end) = rest[mid..].find(')').map(|e| mid + e) else { break };
        out += &rest[..start];
        out += &format!("<a href=\"{}\">{}</a>", &rest[mid + 2..end], &rest[start + 1..mid]);
        rest = &rest[end + 1..];
    }
    out + rest
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn links_become_anchors_and_text_stays() {
        assert_eq!(regex_lite_links("a [3](rec/t.mcap) b"), "a <a href=\"rec/t.mcap\">3</a> b");
        assert_eq!(regex_lite_links("no links [here"), "no links [here");
    }

    #[test]
    fn a_report_becomes_one_page_with_its_tables() {
        let report = Report { md: "# T\n\n| a | b |\n|---|---|\n| 1 | **2** |\n\n- x `y`\n".into(), pictures: Vec::new() };
        let page = html(&report, Path::new("/r"));
        assert!(page.contains("<h1>T</h1>") && page.contains("<th>a</th>") && page.contains("<td><b>2</b></td>") && page.contains("<code>y</code>"), "{page}");
    }
}
