//! Where a suite error points: YAML parse errors and resolver messages
//! turned into file:line:column of the key they are about (a value's span,
//! or the named key inside a mapping), and the field a library's message
//! names.

use super::*;

pub(super) fn yaml_error(path: &str, e: &serde_saphyr::Error) -> SuiteError {
    let message = e.without_snippet().to_string();
    // The message may already carry "line N column M"; keep it whole.
    match e.location() {
        Some(loc) => SuiteError::At {
            path: path.to_string(),
            line: loc.line(),
            column: loc.column(),
            message,
        },
        None => SuiteError::Invalid {
            path: path.to_string(),
            message,
        },
    }
}

/// Error at a spanned value; for serde "unknown field `x`" messages inside a
/// params mapping, point at the key itself when it can be found.
pub(super) fn at<T>(path: &str, text: &str, span: &Spanned<T>, message: String) -> SuiteError {
    let field = field_of(&message);
    at_key(path, text, span, message, field.as_deref())
}

/// Error at a spanned value, moved onto the key `field` when it can be
/// found at or after the value's line.
pub(super) fn at_key<T>(path: &str, text: &str, span: &Spanned<T>, message: String, field: Option<&str>) -> SuiteError {
    let (line, column) = field
        .and_then(|f| find_key_after(text, f, span.referenced.line()))
        .unwrap_or((span.referenced.line(), span.referenced.column()));
    SuiteError::At {
        path: path.to_string(),
        line,
        column,
        message,
    }
}

pub(super) fn find_key_after(text: &str, key: &str, from_line: u64) -> Option<(u64, u64)> {
    for (i, l) in text.lines().enumerate().skip(from_line.saturating_sub(1) as usize) {
        for pat in [format!("{key}:"), format!("\"{key}\":")] {
            if let Some(c) = l.find(&pat) {
                let before = &l[..c];
                if before
                    .chars()
                    .last()
                    .is_none_or(|ch| !ch.is_alphanumeric() && ch != '_')
                {
                    return Some((i as u64 + 1, c as u64 + 1));
                }
            }
        }
    }
    None
}

/// The key of a table or gate an error is about, from its message:
/// `baseline`, `below_agent`, `paper_rows` when it names one, else `fallback`.
pub(super) fn spec_field(message: &str, fallback: &'static str) -> Option<&'static str> {
    ["below_agent", "baseline", "paper_rows"]
        .into_iter()
        .find(|k| message.contains(k))
        .or(Some(fallback))
}

/// The parameter an agent's params error is about: serde's unknown field,
/// or a validation message that starts with "`key` ...".
pub(super) fn param_field(message: &str) -> Option<String> {
    field_of(message).or_else(|| {
        message
            .strip_prefix('`')
            .and_then(|r| r.split('`').next())
            .filter(|k| !k.is_empty() && k.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'))
            .map(str::to_string)
    })
}
