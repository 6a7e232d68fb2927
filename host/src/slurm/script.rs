//! The batch scripts `mcam slurm` writes and submits (and `--dry-run` prints): `#SBATCH`
//! options, then one `mcam reconstruct` with every path absolute, since a task may start in
//! another directory on another node.

use std::path::Path;

/// What a batch script asks for and runs.
#[derive(Debug, Clone, Default)]
pub struct Script {
    /// Comment lines at the top (what it does, how to resubmit).
    pub about: Vec<String>,
    /// `--job-name`.
    pub job_name: String,
    /// `--array`: the shards to run (none: not an array).
    pub array: Option<Vec<u64>>,
    /// `--output`: the log file (`%a` is the array index, `%j` the job id).
    pub output: String,
    /// `--partition`.
    pub partition: Option<String>,
    /// `--time` (Slurm's forms: `MM`, `HH:MM:SS`, `D-HH`).
    pub time: Option<String>,
    /// `--cpus-per-task`.
    pub cpus_per_task: Option<u32>,
    /// `--mem` (Slurm's form: `4G`).
    pub mem: Option<String>,
    /// `--chdir`: where the task starts.
    pub chdir: Option<String>,
    /// Further `#SBATCH` options, each as given (`--gpus=1`, `--account=lab`).
    pub extra: Vec<String>,
    /// The command, each word quoted for the shell.
    pub command: Vec<String>,
    /// Shards in all: the command gets `--shard "${SLURM_ARRAY_TASK_ID}/N" --resume`.
    pub shards: Option<u64>,
}

impl Script {
    /// The script's text.
    pub fn render(&self) -> String {
        let mut s = String::from("#!/bin/bash\n");
        for line in &self.about {
            s.push_str(&format!("# {line}\n"));
        }
        s.push_str(&format!("#SBATCH --job-name={}\n", self.job_name));
        if let Some(a) = &self.array {
            s.push_str(&format!("#SBATCH --array={}\n", array_spec(a)));
        }
        s.push_str(&format!("#SBATCH --output={}\n", self.output));
        if let Some(p) = &self.partition {
            s.push_str(&format!("#SBATCH --partition={p}\n"));
        }
        if let Some(t) = &self.time {
            s.push_str(&format!("#SBATCH --time={t}\n"));
        }
        if let Some(c) = self.cpus_per_task {
            s.push_str(&format!("#SBATCH --cpus-per-task={c}\n"));
        }
        if let Some(m) = &self.mem {
            s.push_str(&format!("#SBATCH --mem={m}\n"));
        }
        if let Some(d) = &self.chdir {
            s.push_str(&format!("#SBATCH --chdir={d}\n"));
        }
        for o in &self.extra {
            s.push_str(&format!("#SBATCH {o}\n"));
        }
        s.push_str("set -euo pipefail\n");
        // Every core the task was given (rayon reads this to size its pool).
        s.push_str("export RAYON_NUM_THREADS=\"${SLURM_CPUS_PER_TASK:-$(nproc)}\"\n");
        let words: Vec<String> = self.command.iter().map(|w| quote(w)).collect();
        s.push_str("exec ");
        s.push_str(&words.join(" "));
        if let Some(n) = self.shards {
            s.push_str(&format!(
                " --shard \"${{SLURM_ARRAY_TASK_ID}}/{n}\" --resume"
            ));
        }
        s.push('\n');
        s
    }
}

/// Indices as Slurm's `--array` list: runs of consecutive ones as ranges (`0-2,5`).
pub fn array_spec(indices: &[u64]) -> String {
    let mut sorted = indices.to_vec();
    sorted.sort_unstable();
    sorted.dedup();
    let mut parts = Vec::new();
    let mut k = 0;
    while k < sorted.len() {
        let start = sorted[k];
        let mut end = start;
        while k + 1 < sorted.len() && sorted[k + 1] == end + 1 {
            k += 1;
            end = sorted[k];
        }
        parts.push(if end == start {
            start.to_string()
        } else {
            format!("{start}-{end}")
        });
        k += 1;
    }
    parts.join(",")
}

/// `word` quoted for the shell where it needs it (single quotes; a quote inside as `'\''`).
pub fn quote(word: &str) -> String {
    let plain = !word.is_empty()
        && word
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"-_./=:,+@%".contains(&b));
    if plain {
        word.to_string()
    } else {
        format!("'{}'", word.replace('\'', r"'\''"))
    }
}

/// A path as a word of the script.
pub fn path_word(p: &Path) -> String {
    p.display().to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_array_script_as_submitted() {
        let s = Script {
            about: vec!["three shards".into()],
            job_name: "mcam-recon".into(),
            array: Some(vec![2, 0, 1, 5]),
            output: "/w/logs/shard-%a.log".into(),
            partition: Some("gpu".into()),
            time: Some("01:00:00".into()),
            cpus_per_task: Some(4),
            mem: None,
            chdir: Some("/w".into()),
            extra: vec!["--gpus=1".into()],
            command: vec![
                "/bin/mcam".into(),
                "reconstruct".into(),
                "/d/my run.zarr".into(),
            ],
            shards: Some(6),
        };
        assert_eq!(
            s.render(),
            "#!/bin/bash\n# three shards\n#SBATCH --job-name=mcam-recon\n#SBATCH --array=0-2,5\n\
             #SBATCH --output=/w/logs/shard-%a.log\n#SBATCH --partition=gpu\n\
             #SBATCH --time=01:00:00\n#SBATCH --cpus-per-task=4\n#SBATCH --chdir=/w\n\
             #SBATCH --gpus=1\nset -euo pipefail\n\
             export RAYON_NUM_THREADS=\"${SLURM_CPUS_PER_TASK:-$(nproc)}\"\n\
             exec /bin/mcam reconstruct '/d/my run.zarr' --shard \"${SLURM_ARRAY_TASK_ID}/6\" --resume\n"
        );
        assert_eq!(quote("it's"), r"'it'\''s'");
        assert_eq!(quote(""), "''");
        assert_eq!(array_spec(&[4]), "4");
    }
}
