//! Locating the real data of ../shared/data for the reader tests: a test
//! that needs it prints a notice and skips when it is absent.

use std::path::PathBuf;

/// `../shared/data/<sub>` beside the repository, or None (with a notice
/// naming `what`) when it is absent.
pub fn shared_data(sub: &str, what: &str) -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data")
        .join(sub);
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!(
            "NOTICE: {} is absent; skipping the real-data {what} test",
            dir.display()
        );
        None
    }
}
