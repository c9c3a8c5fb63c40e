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

/// 1-based line of the header of `[table]` or of its first sub-table `[table.x]`.
pub fn line_of_table(text: &str, table: &str) -> Option<usize> {
    text.lines()
        .position(|line| {
            line.trim()
                .strip_prefix('[')
                .and_then(|l| l.strip_suffix(']'))
                .map(str::trim)
                .is_some_and(|h| {
                    h == table || h.strip_prefix(table).is_some_and(|r| r.starts_with('.'))
                })
        })
        .map(|i| i + 1)
}

/// 1-based line where the `axis`-th `[[axis]]` (0-based) sets `table.key`: in an `[axis.table]` section
/// after it, or as its shorthand (`node_id`, `sensor_frame_id`, `name`) directly under it.
pub fn line_of_axis_key(text: &str, axis: usize, dotted: &str) -> Option<usize> {
    let (table, key) = dotted.rsplit_once('.').unwrap_or(("", dotted));
    let shorthand = match dotted {
        "drive.node_id" => Some("node_id"),
        "sensor.frame_id" => Some("sensor_frame_id"),
        "axis.name" => Some("name"),
        _ => None,
    };
    let mut seen: Option<usize> = None;
    let mut current = String::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line == "[[axis]]" {
            seen = Some(seen.map_or(0, |n| n + 1));
            current.clear();
            continue;
        }
        if let Some(header) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            current = header.trim().to_string();
            continue;
        }
        if seen != Some(axis) {
            continue;
        }
        let Some((k, _)) = line.split_once('=') else {
            continue;
        };
        let k = k.trim();
        let in_table = current.strip_prefix("axis.") == Some(table) && k == key;
        let direct = current.is_empty() && shorthand == Some(k);
        if in_table || direct {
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
    fn finds_keys_of_the_right_axis() {
        let src = "[drive]\nnode_id = 1\n[[axis]]\nname = \"a\"\n[[axis]]\nname = \"b\"\nnode_id = 3\n[axis.limits]\ntorque_nm = 1\n";
        assert_eq!(line_of_axis_key(src, 1, "drive.node_id"), Some(7));
        assert_eq!(line_of_axis_key(src, 0, "drive.node_id"), None);
        assert_eq!(line_of_axis_key(src, 1, "limits.torque_nm"), Some(9));
        assert_eq!(line_of_axis_key(src, 0, "axis.name"), Some(4));
    }

    #[test]
    fn offsets_map_to_lines() {
        assert_eq!(line_of_offset(SRC, 0), 1);
        assert_eq!(line_of_offset(SRC, 4), 2);
        assert_eq!(line_of_offset(SRC, 10_000), 7);
    }
}
