//! Long videos on a cluster: `mcam slurm` reconstructs a run as a Slurm job array, one task
//! per shard of frames, each task an `mcam reconstruct --shard I/N --resume` into one store
//! made beforehand with room for every frame ([`crate::reconstruction::part`]).
//!
//! - [`Scheduler`]: the small trait the cluster sits behind (submit a batch script, list a
//!   job's tasks and their states); [`command::Slurm`] runs Slurm's own `sbatch` and
//!   `scontrol`, [`fake::FakeScheduler`] records what was submitted and answers scripted
//!   states, for tests without a cluster.
//! - [`script`]: the batch scripts, as `--dry-run` shows them.
//! - [`submit`](mod@submit): make the store (here, or in a training job the array waits for), submit the
//!   shards whose frames are not all marked done, follow the jobs with `--wait`, and check the
//!   store at the end. A task that failed or was cancelled leaves its frames not done, so
//!   running the same command again submits only those shards.

pub mod command;
pub mod fake;
pub mod script;
pub mod submit;

pub use command::Slurm;
pub use fake::FakeScheduler;
pub use submit::{SlurmOptions, SlurmReport, submit};

use std::path::Path;

/// Why a cluster run failed.
#[derive(Debug, thiserror::Error)]
pub enum SlurmError {
    /// A Slurm command could not be run, or failed.
    #[error("{command}: {message}")]
    Command {
        /// The command line.
        command: String,
        /// What it said, or why it could not run.
        message: String,
    },
    /// A Slurm command's answer could not be read.
    #[error("cannot read {command}'s answer `{answer}`")]
    Answer {
        /// The command.
        command: String,
        /// What it printed.
        answer: String,
    },
    /// The reconstruction (making the store, or reading it back) failed.
    #[error(transparent)]
    Recon(#[from] crate::reconstruction::ReconError),
    /// The options do not allow it.
    #[error("{0}")]
    Input(String),
    /// A file of the job's folder could not be written or read.
    #[error("{path}: {source}")]
    File {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The jobs ended with frames not done.
    #[error(
        "{missing} of {frames} frames are not done (shards {shards:?}; {tasks}): run the \
         same command again to resubmit only those shards"
    )]
    Incomplete {
        /// Frames not done.
        missing: u64,
        /// Frames in all.
        frames: u64,
        /// The shards holding them.
        shards: Vec<u64>,
        /// The tasks that did not complete, in words, with their logs.
        tasks: String,
    },
}

/// One task of a job, as the scheduler reports it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Task {
    /// The array index (`None` for a job that is not an array).
    pub index: Option<u64>,
    /// Slurm's state word (`PENDING`, `RUNNING`, `COMPLETED`, `CANCELLED`, ...).
    pub state: String,
}

impl Task {
    /// Whether the task has ended (well or not) and will not run again by itself.
    pub fn ended(&self) -> bool {
        matches!(
            self.state.as_str(),
            "COMPLETED"
                | "FAILED"
                | "CANCELLED"
                | "TIMEOUT"
                | "NODE_FAIL"
                | "PREEMPTED"
                | "BOOT_FAIL"
                | "DEADLINE"
                | "OUT_OF_MEMORY"
                | "REVOKED"
                | "SPECIAL_EXIT"
        )
    }
}

/// A cluster's batch scheduler, as `mcam slurm` uses it.
pub trait Scheduler {
    /// Submit the batch script at `script` with these extra `sbatch` arguments; the job's id.
    fn submit(&mut self, script: &Path, extra: &[String]) -> Result<String, SlurmError>;
    /// The tasks of job `job` and their states (an array's pending tasks each listed); empty
    /// when the scheduler no longer knows the job (it ended long enough ago).
    fn tasks(&mut self, job: &str) -> Result<Vec<Task>, SlurmError>;
}
