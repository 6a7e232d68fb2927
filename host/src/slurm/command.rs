//! The real cluster: Slurm's `sbatch --parsable` to submit, `scontrol -o show job` to follow
//! (it needs no accounting database, which `sacct` does; a job it no longer knows has ended).

use std::path::{Path, PathBuf};
use std::process::Command;

use super::{Scheduler, SlurmError, Task};

/// Slurm, through its commands.
#[derive(Debug, Clone)]
pub struct Slurm {
    /// The `sbatch` command.
    pub sbatch: PathBuf,
    /// The `scontrol` command.
    pub scontrol: PathBuf,
}

impl Default for Slurm {
    fn default() -> Self {
        Self {
            sbatch: "sbatch".into(),
            scontrol: "scontrol".into(),
        }
    }
}

/// Run `cmd`; its standard output, or what went wrong.
fn output(cmd: &mut Command) -> Result<(bool, String, String), SlurmError> {
    let line = format!("{cmd:?}").replace('"', "");
    let out = cmd.output().map_err(|e| SlurmError::Command {
        command: line,
        message: format!("cannot run it: {e} (is Slurm installed, and on PATH?)"),
    })?;
    Ok((
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).trim().to_string(),
    ))
}

impl Scheduler for Slurm {
    fn submit(&mut self, script: &Path, extra: &[String]) -> Result<String, SlurmError> {
        let mut cmd = Command::new(&self.sbatch);
        cmd.arg("--parsable").args(extra).arg(script);
        let line = format!("{cmd:?}").replace('"', "");
        let (ok, out, err) = output(&mut cmd)?;
        if !ok {
            return Err(SlurmError::Command {
                command: line,
                message: err,
            });
        }
        // `--parsable` prints `id` or `id;cluster`.
        let id = out
            .trim()
            .split(';')
            .next()
            .unwrap_or("")
            .trim()
            .to_string();
        if id.is_empty() || !id.bytes().all(|b| b.is_ascii_digit()) {
            return Err(SlurmError::Answer {
                command: "sbatch".into(),
                answer: out.trim().into(),
            });
        }
        Ok(id)
    }

    fn tasks(&mut self, job: &str) -> Result<Vec<Task>, SlurmError> {
        let mut cmd = Command::new(&self.scontrol);
        cmd.args(["-o", "show", "job", job]);
        let line = format!("{cmd:?}").replace('"', "");
        let (ok, out, err) = output(&mut cmd)?;
        if !ok {
            if err.contains("Invalid job id") {
                return Ok(Vec::new());
            }
            return Err(SlurmError::Command {
                command: line,
                message: err,
            });
        }
        parse_show_job(&out)
    }
}

/// The tasks in `scontrol -o show job`'s answer: one line per job record, `Key=Value` words;
/// an array's pending tasks share one record whose `ArrayTaskId` is a list (`1-3,5%2`).
pub fn parse_show_job(text: &str) -> Result<Vec<Task>, SlurmError> {
    let mut tasks = Vec::new();
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let field = |key: &str| {
            line.split_whitespace()
                .find_map(|w| w.strip_prefix(key).and_then(|v| v.strip_prefix('=')))
        };
        let bad = || SlurmError::Answer {
            command: "scontrol show job".into(),
            answer: line.chars().take(200).collect(),
        };
        let state = field("JobState").ok_or_else(bad)?.to_string();
        match field("ArrayTaskId") {
            None | Some("N/A") => tasks.push(Task { index: None, state }),
            Some(list) => {
                for index in expand_indices(list).ok_or_else(bad)? {
                    tasks.push(Task {
                        index: Some(index),
                        state: state.clone(),
                    });
                }
            }
        }
    }
    Ok(tasks)
}

/// `0-2,5` (with an optional `%limit`) as its indices.
fn expand_indices(list: &str) -> Option<Vec<u64>> {
    let list = list.split('%').next()?;
    let mut out = Vec::new();
    for part in list.split(',') {
        // A stepped range `0-10:2`.
        let (range, step) = match part.split_once(':') {
            Some((r, s)) => (r, s.parse::<u64>().ok().filter(|s| *s > 0)?),
            None => (part, 1),
        };
        match range.split_once('-') {
            Some((a, b)) => {
                let (a, b): (u64, u64) = (a.parse().ok()?, b.parse().ok()?);
                if b < a || b - a > 1_000_000 {
                    return None;
                }
                out.extend((a..=b).step_by(step as usize));
            }
            None => out.push(range.parse().ok()?),
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_scontrols_records_of_an_array() {
        // As Slurm 22.05 prints them (shortened): two tasks run or ran, two still pend.
        let text = "JobId=2 ArrayJobId=1 ArrayTaskId=0 JobName=a.sh UserId=root(0) JobState=COMPLETED Reason=None\n\
                    JobId=3 ArrayJobId=1 ArrayTaskId=1 JobName=a.sh JobState=CANCELLED Reason=None\n\
                    JobId=1 ArrayJobId=1 ArrayTaskId=2-3%4 JobName=a.sh JobState=PENDING Reason=Resources\n";
        let tasks = parse_show_job(text).unwrap();
        let got: Vec<_> = tasks.iter().map(|t| (t.index, t.state.as_str())).collect();
        assert_eq!(
            got,
            [
                (Some(0), "COMPLETED"),
                (Some(1), "CANCELLED"),
                (Some(2), "PENDING"),
                (Some(3), "PENDING")
            ]
        );
        assert!(tasks[0].ended() && tasks[1].ended() && !tasks[2].ended());
        let one = parse_show_job("JobId=7 JobName=x JobState=RUNNING\n").unwrap();
        assert_eq!(
            one,
            [Task {
                index: None,
                state: "RUNNING".into()
            }]
        );
        assert_eq!(expand_indices("0-6:3,9"), Some(vec![0, 3, 6, 9]));
        assert!(parse_show_job("JobId=7 JobName=x\n").is_err());
        assert!(parse_show_job("JobId=7 ArrayTaskId=3-1 JobState=PENDING\n").is_err());
    }
}
