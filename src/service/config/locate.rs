//! Service side. Point at the line of a TOML source that holds a value, for error messages.

/// 1-based line number of a byte offset.
pub fn line_of_offset(text: &str, offset: usize) -> usize {
    let end = offset.min(text.len());
    text.as_bytes()[..end]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

/// 1-based line of `table.key = ...` in a file of plain `[table]` sections and `key = value` lines.
pub fn line_of_key(text: &str, dotted: &str) -> Option<usize> {
    let (table, key) = dotted.rsplit_once('.')?;
    let mut current = "";
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if let Some(header) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            current = header.trim();
        } else if current == table
            && let Some((k, _)) = line.split_once('=')
            && k.trim() == key
        {
            return Some(i + 1);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    const SRC: &str = "[a]\nx = 1\n# x = 2\n[b]\n  x = 3\ny=4\n";

    #[test]
    fn finds_keys_in_their_own_table() {
        assert_eq!(line_of_key(SRC, "a.x"), Some(2));
        assert_eq!(line_of_key(SRC, "b.x"), Some(5));
        assert_eq!(line_of_key(SRC, "b.y"), Some(6));
        assert_eq!(line_of_key(SRC, "a.y"), None);
        assert_eq!(line_of_key(SRC, "nodot"), None);
    }

    #[test]
    fn offsets_map_to_lines() {
        assert_eq!(line_of_offset(SRC, 0), 1);
        assert_eq!(line_of_offset(SRC, 4), 2);
        assert_eq!(line_of_offset(SRC, 10_000), 7);
    }
}
