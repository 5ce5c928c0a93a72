//! Locating keys of a TOML document: the line and column of a key path (for semantic
//! errors), and the key path at a byte offset (for the parser's type errors).

use std::ops::Range;
use toml_edit::{Document, Item, Table, Value};

/// 1-based line and column of byte `offset` in `text`.
pub fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

/// One step of a key path.
#[derive(Clone, Debug, PartialEq)]
pub enum Key {
    /// A table key.
    Name(String),
    /// An array index.
    Index(usize),
}

/// Formats a key path as `a.b[2].c`.
pub fn format_path(path: &[Key]) -> String {
    let mut s = String::new();
    for k in path {
        match k {
            Key::Name(n) => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(n);
            }
            Key::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

/// Parses `a.b[2].c` into keys.
pub fn parse_path(path: &str) -> Vec<Key> {
    let mut out = Vec::new();
    for part in path.split('.') {
        let (name, mut rest) = match part.find('[') {
            Some(b) => (&part[..b], &part[b..]),
            None => (part, ""),
        };
        if !name.is_empty() {
            out.push(Key::Name(name.to_string()));
        }
        while let (Some(s), Some(e)) = (rest.find('['), rest.find(']')) {
            if let Ok(i) = rest[s + 1..e].parse() {
                out.push(Key::Index(i));
            }
            rest = &rest[e + 1..];
        }
    }
    out
}

#[derive(Clone, Copy)]
enum Node<'a> {
    Item(&'a Item),
    Table(&'a Table),
    Value(&'a Value),
}

impl<'a> Node<'a> {
    fn child(self, k: &Key) -> Option<(Node<'a>, Option<Range<usize>>)> {
        let table = match self {
            Node::Table(t) | Node::Item(Item::Table(t)) => Some(t),
            _ => None,
        };
        match (k, table, self) {
            (Key::Name(n), Some(t), _) => t
                .get_key_value(n)
                .map(|(key, it)| (Node::Item(it), key.span())),
            (Key::Index(i), _, Node::Item(Item::ArrayOfTables(a))) => {
                a.get(*i).map(|t| (Node::Table(t), t.span()))
            }
            (
                Key::Name(n),
                None,
                Node::Item(Item::Value(Value::InlineTable(t))) | Node::Value(Value::InlineTable(t)),
            ) => t
                .get_key_value(n)
                .map(|(key, v)| (Node::Item(v), key.span().or(v.span()))),
            (
                Key::Index(i),
                None,
                Node::Item(Item::Value(Value::Array(a))) | Node::Value(Value::Array(a)),
            ) => a.get(*i).map(|v| (Node::Value(v), v.span())),
            _ => None,
        }
    }

    fn children(self) -> Vec<(Key, Node<'a>, Option<Range<usize>>)> {
        let mut out = Vec::new();
        match self {
            Node::Table(t) | Node::Item(Item::Table(t)) => {
                for (k, it) in t.iter() {
                    // from the key to the end of its value
                    let span =
                        t.get_key_value(k)
                            .and_then(|(key, it)| match (key.span(), it.span()) {
                                (Some(a), Some(b)) => Some(a.start.min(b.start)..a.end.max(b.end)),
                                (a, b) => a.or(b),
                            });
                    out.push((Key::Name(k.to_string()), Node::Item(it), span));
                }
            }
            Node::Item(Item::ArrayOfTables(a)) => {
                for (i, t) in a.iter().enumerate() {
                    out.push((Key::Index(i), Node::Table(t), t.span()));
                }
            }
            Node::Item(Item::Value(v)) | Node::Value(v) => match v {
                Value::InlineTable(t) => {
                    for (k, v) in t.iter() {
                        let span = t.get_key_value(k).and_then(|(key, v)| {
                            v.span().or(key.span()).map(|s| {
                                let start = key.span().map_or(s.start, |ks| ks.start.min(s.start));
                                start..s.end
                            })
                        });
                        out.push((Key::Name(k.to_string()), Node::Value(v), span));
                    }
                }
                Value::Array(a) => {
                    for (i, v) in a.iter().enumerate() {
                        out.push((Key::Index(i), Node::Value(v), v.span()));
                    }
                }
                _ => {}
            },
            _ => {}
        }
        out
    }
}

/// The byte span of the key at `path` (or of its deepest existing ancestor).
pub fn span_of(doc: &Document<String>, path: &[Key]) -> Option<Range<usize>> {
    let mut node = Node::Item(doc.as_item());
    let mut best = None;
    for k in path {
        match node.child(k) {
            Some((n, span)) => {
                best = span.or(best);
                node = n;
            }
            None => break,
        }
    }
    best
}

/// The deepest key path whose item contains byte `offset`.
pub fn path_at(doc: &Document<String>, offset: usize) -> Vec<Key> {
    let mut path = Vec::new();
    let mut node = Node::Item(doc.as_item());
    'down: loop {
        for (k, child, span) in node.children() {
            let inside = span
                .as_ref()
                .is_some_and(|s| s.start <= offset && offset < s.end.max(s.start + 1));
            let table_like = matches!(
                child,
                Node::Table(_) | Node::Item(Item::Table(_)) | Node::Item(Item::ArrayOfTables(_))
            );
            if inside || (table_like && contains_offset(child, offset)) {
                path.push(k);
                node = child;
                continue 'down;
            }
        }
        break;
    }
    path
}

fn contains_offset(node: Node, offset: usize) -> bool {
    node.children().into_iter().any(|(_, c, span)| {
        span.is_some_and(|s| s.start <= offset && offset < s.end.max(s.start + 1))
            || contains_offset(c, offset)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOC: &str = "name = \"a\"\n[domain]\nlo = [0, 0, 0]\nhi = [1, 2, 3]\n[[stages]]\nname = \"one\"\n[[stages]]\nname = \"two\"\nmax_time = -1\ninner = { a = 1, b = 2 }\n";

    #[test]
    fn spans_and_paths() {
        let doc: Document<String> = DOC.parse().unwrap();
        let s = span_of(&doc, &parse_path("stages[1].max_time")).unwrap();
        assert_eq!(line_col(DOC, s.start), (9, 1));
        let s = span_of(&doc, &parse_path("domain.hi")).unwrap();
        assert_eq!(line_col(DOC, s.start).0, 4);
        let off = DOC.find("-1").unwrap();
        assert_eq!(format_path(&path_at(&doc, off)), "stages[1].max_time");
        let off = DOC.find("b = 2").unwrap() + 4;
        assert_eq!(format_path(&path_at(&doc, off)), "stages[1].inner.b");
        assert_eq!(format_path(&parse_path("a.b[2].c")), "a.b[2].c");
    }
}
