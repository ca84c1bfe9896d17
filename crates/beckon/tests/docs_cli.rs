//! The manual stays true: every relative link in README.md and docs/ resolves, and every
//! `beckon ...` command they show names subcommands and flags that `--help` lists.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// README.md and every page of docs/.
fn pages() -> Vec<PathBuf> {
    let mut out = vec![root().join("README.md")];
    let mut docs: Vec<PathBuf> = std::fs::read_dir(root().join("docs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .collect();
    docs.sort();
    out.extend(docs);
    out
}

/// The text of a page's code: each fenced block's lines (continuations joined) and each inline
/// code span (one span may wrap over lines).
fn code_of(md: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut prose = String::new();
    let mut fence: Option<Vec<String>> = None;
    for line in md.lines() {
        if line.trim_start().starts_with("```") {
            match fence.take() {
                Some(block) => out.extend(join_continuations(&block)),
                None => fence = Some(Vec::new()),
            }
            continue;
        }
        match &mut fence {
            Some(block) => block.push(line.to_owned()),
            None => {
                prose.push_str(line);
                prose.push('\n');
            }
        }
    }
    // Inline spans: text between single backticks (this manual uses no double-backtick spans).
    let mut parts = prose.split('`');
    parts.next();
    while let Some(code) = parts.next() {
        out.push(code.replace('\n', " "));
        parts.next();
    }
    out
}

fn join_continuations(lines: &[String]) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    for l in lines {
        match l.trim_end().strip_suffix('\\') {
            Some(head) => {
                cur.push_str(head);
                cur.push(' ');
            }
            None => {
                cur.push_str(l);
                out.push(std::mem::take(&mut cur));
            }
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// The commands a piece of code runs: the words after each `beckon` (or `cargo run --release --`),
/// up to the end of that shell command.
fn commands_in(code: &str) -> Vec<Vec<String>> {
    // A shell comment is prose.
    let code = match code.find(" #") {
        Some(i) => &code[..i],
        None if code.trim_start().starts_with('#') => "",
        None => code,
    };
    let code = code.replace("cargo run --release --locked --quiet --", " beckon").replace("cargo run --release --", " beckon");
    let words: Vec<&str> = code.split_whitespace().collect();
    let mut out = Vec::new();
    for (i, w) in words.iter().enumerate() {
        let is_beckon = *w == "beckon" || w.ends_with("/beckon");
        if !is_beckon || i + 1 == words.len() {
            continue;
        }
        let mut cmd = Vec::new();
        for &w in &words[i + 1..] {
            if ["&&", ";", "|", "||", ">", "2>", "#", "then", "beckon"].contains(&w) || w.starts_with('#') {
                break;
            }
            cmd.push(w.trim_end_matches(';').to_owned());
            if w.ends_with(';') {
                break;
            }
        }
        out.push(cmd);
    }
    out
}

struct Help {
    cache: HashMap<Vec<String>, String>,
}

impl Help {
    fn of(&mut self, path: &[String]) -> &str {
        self.cache.entry(path.to_vec()).or_insert_with(|| {
            let o = Command::new(env!("CARGO_BIN_EXE_beckon")).args(path).arg("--help").output().unwrap();
            assert!(o.status.success(), "beckon {} --help failed", path.join(" "));
            String::from_utf8(o.stdout).unwrap()
        })
    }

    fn subcommands(&mut self, path: &[String]) -> Vec<String> {
        let help = self.of(path);
        let Some(start) = help.find("Commands:\n") else { return Vec::new() };
        help[start + "Commands:\n".len()..]
            .lines()
            .take_while(|l| !l.trim().is_empty())
            .filter_map(|l| l.split_whitespace().next().map(str::to_owned))
            .collect()
    }
}

/// `--name` as a flag word: the leading dashes and the name's letters, digits and dashes.
fn flag_of(word: &str) -> Option<String> {
    let w = word.trim_start_matches(['[', '(', '"', '\'']);
    let rest = w.strip_prefix("--")?;
    let name: String = rest.chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '-').collect();
    (!name.is_empty()).then(|| format!("--{name}"))
}

fn lists_flag(help: &str, flag: &str) -> bool {
    help.match_indices(flag).any(|(i, _)| {
        let after = help[i + flag.len()..].chars().next();
        let before = help[..i].chars().next_back();
        !after.is_some_and(|c| c.is_ascii_alphanumeric() || c == '-') && !before.is_some_and(|c| c.is_ascii_alphanumeric() || c == '-')
    })
}

#[test]
fn every_relative_link_in_the_manual_resolves() {
    let mut broken = Vec::new();
    let mut seen = 0;
    for page in pages() {
        let md = std::fs::read_to_string(&page).unwrap();
        for (i, _) in md.match_indices("](") {
            let rest = &md[i + 2..];
            let Some(end) = rest.find(')') else { continue };
            let target = rest[..end].split_whitespace().next().unwrap_or("");
            if target.is_empty() || target.starts_with('#') || target.contains("://") || target.starts_with("mailto:") {
                continue;
            }
            seen += 1;
            let file = target.split('#').next().unwrap_or(target);
            if !page.parent().unwrap().join(file).exists() {
                broken.push(format!("{}: {target}", page.display()));
            }
        }
    }
    assert!(seen > 20, "only {seen} relative links found: is the parser reading the pages?");
    assert!(broken.is_empty(), "links that do not resolve:\n{}", broken.join("\n"));
}

#[test]
fn every_command_in_the_manual_is_one_beckon_accepts() {
    let mut help = Help { cache: HashMap::new() };
    let mut wrong = Vec::new();
    let mut checked = 0;
    for page in pages() {
        let md = std::fs::read_to_string(&page).unwrap();
        for code in code_of(&md) {
            for words in commands_in(&code) {
                let mut path: Vec<String> = Vec::new();
                let mut descending = true;
                for w in &words {
                    if let Some(flag) = flag_of(w) {
                        descending = false;
                        checked += 1;
                        if !lists_flag(help.of(&path), &flag) {
                            wrong.push(format!(
                                "{}: `beckon {}`: {flag} is not a flag of `beckon {}`",
                                page.display(),
                                words.join(" "),
                                path.join(" ")
                            ));
                        }
                    } else if descending {
                        if help.subcommands(&path).contains(w) {
                            path.push(w.clone());
                            checked += 1;
                        } else {
                            descending = false;
                            // A word where a subcommand is expected, at the top: not a command.
                            if path.is_empty() && w.chars().all(|c| c.is_ascii_lowercase() || c == '-') && !w.is_empty() {
                                wrong.push(format!("{}: `beckon {}`: no subcommand `{w}`", page.display(), words.join(" ")));
                            }
                        }
                    }
                }
            }
        }
    }
    assert!(checked > 200, "only {checked} subcommands and flags checked: is the parser reading the pages?");
    assert!(wrong.is_empty(), "{} commands the binary does not accept:\n{}", wrong.len(), wrong.join("\n"));
}

#[test]
fn the_parser_finds_commands_flags_and_stops_at_the_shell() {
    // A check that never finds anything passes everything: pin what it reads.
    let code = code_of(
        "Run `beckon run --source a.mp4\n--tau 0.5` then:\n```sh\nbeckon eval model --model m.bkn \\\n  --data d && ls # beckon x\n```\n",
    );
    let cmds: Vec<Vec<String>> = code.iter().flat_map(|c| commands_in(c)).collect();
    assert_eq!(cmds, [vec!["eval", "model", "--model", "m.bkn", "--data", "d"], vec!["run", "--source", "a.mp4", "--tau", "0.5"]]);
    assert_eq!(flag_of("[--data-share"), Some("--data-share".into()));
    assert_eq!(flag_of("--k=0,4]"), Some("--k".into()));
    assert!(lists_flag("  --tau <TAU>\n", "--tau") && !lists_flag("  --tau-max <X>\n", "--tau"));
}
