//! A small INI tokenizer for CiA 306 files, hand-written on purpose: the INI crates (rust-ini,
//! configparser) return values without their line numbers, and every error here must name its line.
//! CiA 306 quirks it keeps: section and key names are case-insensitive, `;` starts a comment line only
//! at the line's start (a value may contain `;`), a repeated section adds to the first (later keys win),
//! and lines that are no `key=value` are kept aside as [`Stray`] for the reader to judge.

use std::collections::HashMap;

use crate::error::{Error, Location};

#[derive(Debug)]
pub struct Entry {
    pub key: String,
    pub value: String,
    pub line: u32,
}

#[derive(Debug)]
pub struct Section {
    /// As written, without brackets.
    pub name: String,
    pub line: u32,
    pub entries: Vec<Entry>,
}

impl Section {
    /// The entry of a key, case-insensitive; the last one where a key repeats.
    pub fn get(&self, key: &str) -> Option<&Entry> {
        self.entries
            .iter()
            .rev()
            .find(|e| e.key.eq_ignore_ascii_case(key))
    }
}

/// A line that is neither `key=value`, a section header nor a comment, or one before any section.
#[derive(Debug)]
pub struct Stray {
    pub line: u32,
    pub section: Option<usize>,
    pub text: String,
}

#[derive(Debug, Default)]
pub struct Ini {
    pub sections: Vec<Section>,
    pub stray: Vec<Stray>,
    by_name: HashMap<String, usize>,
}

impl Ini {
    pub fn parse(text: &str, file: &str) -> Result<Ini, Error> {
        let mut ini = Ini::default();
        let mut current: Option<usize> = None;
        for (n, raw) in text.split('\n').enumerate() {
            let line = u32::try_from(n + 1).unwrap_or(u32::MAX);
            let l = raw.trim_end_matches('\r').trim();
            if l.is_empty() || l.starts_with(';') || l.starts_with('#') {
                continue;
            }
            let at = |context: &str| Location::Line {
                line,
                context: context.to_owned(),
            };
            if let Some(rest) = l.strip_prefix('[') {
                let Some(name) = rest.strip_suffix(']') else {
                    return Err(Error::parse(
                        file,
                        at("section header"),
                        "`]` closing the section name",
                        l,
                    ));
                };
                let name = name.trim().to_owned();
                let key = name.to_ascii_uppercase();
                let idx = match ini.by_name.get(&key) {
                    Some(&i) => i,
                    None => {
                        ini.sections.push(Section {
                            name,
                            line,
                            entries: Vec::new(),
                        });
                        ini.by_name.insert(key, ini.sections.len() - 1);
                        ini.sections.len() - 1
                    }
                };
                current = Some(idx);
                continue;
            }
            let Some((k, v)) = l.split_once('=').filter(|_| current.is_some()) else {
                // Kept for the reader to judge: inside an object it is an error, in a vendor's
                // free-text section or before the first section it is noise.
                ini.stray.push(Stray {
                    line,
                    section: current,
                    text: l.to_owned(),
                });
                continue;
            };
            let Some(sec) = current.and_then(|i| ini.sections.get_mut(i)) else {
                continue;
            };
            sec.entries.push(Entry {
                key: k.trim().to_owned(),
                value: v.trim().to_owned(),
                line,
            });
        }
        Ok(ini)
    }

    pub fn section(&self, name: &str) -> Option<&Section> {
        self.by_name
            .get(&name.to_ascii_uppercase())
            .map(|&i| &self.sections[i])
    }
}
