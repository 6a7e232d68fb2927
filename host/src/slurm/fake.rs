//! A scheduler for tests without a cluster: it records every submission (the script's text
//! and the extra arguments) and answers the task states a test sets, job by job: a sequence
//! of answers, one per question, the last repeated (a job that runs, then ends).

use std::collections::{BTreeMap, VecDeque};
use std::path::Path;

use super::{Scheduler, SlurmError, Task};

/// One submission the fake received.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Submission {
    /// The id it was given.
    pub id: String,
    /// The script's text when it was submitted.
    pub script: String,
    /// The extra `sbatch` arguments.
    pub extra: Vec<String>,
}

/// A scheduler that runs nothing.
#[derive(Debug, Default, Clone)]
pub struct FakeScheduler {
    /// What was submitted, in order.
    pub submitted: Vec<Submission>,
    answers: BTreeMap<String, VecDeque<Vec<Task>>>,
    next: u64,
}

impl FakeScheduler {
    /// A fake whose first job is `first`.
    pub fn starting_at(first: u64) -> Self {
        Self {
            next: first,
            ..Self::default()
        }
    }

    /// Answer the questions about `job` with `answers` in turn, the last one from then on
    /// (a job never answered for is unknown, as one that ended long ago).
    pub fn answer(&mut self, job: &str, answers: Vec<Vec<Task>>) {
        self.answers.insert(job.to_string(), answers.into());
    }
}

impl Scheduler for FakeScheduler {
    fn submit(&mut self, script: &Path, extra: &[String]) -> Result<String, SlurmError> {
        let text = std::fs::read_to_string(script).map_err(|source| SlurmError::File {
            path: script.to_path_buf(),
            source,
        })?;
        self.next += 1;
        let id = self.next.to_string();
        self.submitted.push(Submission {
            id: id.clone(),
            script: text,
            extra: extra.to_vec(),
        });
        Ok(id)
    }

    fn tasks(&mut self, job: &str) -> Result<Vec<Task>, SlurmError> {
        let Some(queue) = self.answers.get_mut(job) else {
            return Ok(Vec::new());
        };
        let answer = if queue.len() > 1 {
            queue.pop_front()
        } else {
            queue.front().cloned()
        };
        Ok(answer.unwrap_or_default())
    }
}
