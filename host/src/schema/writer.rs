//! A store's writer lock (`.mcam-writer.json` in a store being written, [`crate::store::output`]):
//! which process holds the store, so that a second writer is told who.

use serde::{Deserialize, Serialize};

/// The lock file's record.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct WriterLock {
    /// The writing process.
    pub pid: u32,
    /// Its command line.
    pub command: String,
    /// The machine it runs on (absent in locks written before it was recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub host: Option<String>,
}

impl WriterLock {
    /// The lock of this process.
    pub fn of_this_process() -> Self {
        Self {
            pid: std::process::id(),
            command: std::env::args().collect::<Vec<_>>().join(" "),
            host: this_host(),
        }
    }

    /// The lock a file's text records, if it is one (a lock being written may be empty).
    pub fn parse(text: &str) -> Option<Self> {
        serde_json::from_str(text).ok()
    }
}

/// This machine's name, where the system tells it.
pub fn this_host() -> Option<String> {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
}
