//! Reconstructing part of a run into a store made for the whole of it: the store is created
//! first with every frame's room ([`Stage::Prepare`], training and saving the network where
//! one is needed), then independent processes (a Slurm job array's tasks, see
//! [`crate::slurm`]) each write their own frames ([`Stage::Frames`]), which are disjoint
//! chunks; each frame counts once its `done` mark is set, so `--resume` redoes only the frames
//! not marked.
//!
//! A part joins a store only where it would write what the store's maker would have: the same
//! run, calibration, canvas, method and settings, and for the CNN the same saved network (by
//! its CRC-32C) ([`same_work`]).

use std::ops::Range;

use serde_json::Value;

use crate::schema::reconstruction::Attributes;

use super::ReconError;
use super::ome::Layout;
use crate::store::output::Overwrite;

/// How a new store is made: whether an existing one is replaced, and its layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Create {
    /// What to do where the output exists.
    pub overwrite: Overwrite,
    /// The store's layout.
    pub layout: Layout,
}

impl From<Overwrite> for Create {
    /// The default layout (OME-Zarr).
    fn from(overwrite: Overwrite) -> Self {
        Self {
            overwrite,
            layout: Layout::default(),
        }
    }
}

/// What one `mcam reconstruct` process does.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Stage {
    /// Create the store and reconstruct every frame (the default).
    Whole(Create),
    /// Create the store with room for every frame and write none (train and save the network
    /// first where the method needs one).
    Prepare(Create),
    /// Reconstruct these frames into the existing store; with `resume`, only those not
    /// marked done.
    Frames {
        /// Which frames.
        set: FrameSet,
        /// Skip the frames marked done.
        resume: bool,
    },
}

/// Frames of a run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FrameSet {
    /// Every frame.
    All,
    /// `start..end`.
    Range(Range<u64>),
    /// Shard `index` (from 0) of `count` contiguous, equal-as-can-be shards ([`shard_range`]).
    Shard {
        /// Which shard, from 0.
        index: u64,
        /// Shards in all.
        count: u64,
    },
}

impl FrameSet {
    /// The frames of a run of `total` frames, ascending; an error names a set outside it.
    pub fn frames(&self, total: u64) -> Result<Vec<u64>, ReconError> {
        match self {
            Self::All => Ok((0..total).collect()),
            Self::Range(r) => {
                if r.start >= r.end || r.end > total {
                    return Err(ReconError::Input(format!(
                        "frames {}..{} are not inside the run's 0..{total}",
                        r.start, r.end
                    )));
                }
                Ok(r.clone().collect())
            }
            Self::Shard { index, count } => {
                if *count == 0 || index >= count {
                    return Err(ReconError::Input(format!(
                        "shard {index}/{count} does not exist: shards count from 0 to {}",
                        count.saturating_sub(1)
                    )));
                }
                Ok(shard_range(*index, *count, total).collect())
            }
        }
    }

    /// Parse `I/N` (shard `I` of `N`, from 0).
    pub fn parse_shard(s: &str) -> Result<Self, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("`{s}` is not a shard: write I/N (shard I of N, from 0)"))?;
        let index: u64 = i
            .trim()
            .parse()
            .map_err(|_| format!("`{i}` in shard `{s}` is not a shard number"))?;
        let count: u64 = n
            .trim()
            .parse()
            .map_err(|_| format!("`{n}` in shard `{s}` is not a count"))?;
        if count == 0 || index >= count {
            return Err(format!(
                "shard `{s}` does not exist: shards count from 0 to N-1"
            ));
        }
        Ok(Self::Shard { index, count })
    }
}

/// The frames of shard `index` of `count` over `total` frames: contiguous, the shards
/// together every frame once, their lengths differing by at most one (a shard past the
/// frames, where there are more shards than frames, is empty).
pub fn shard_range(index: u64, count: u64, total: u64) -> Range<u64> {
    let count = count.max(1);
    let at = |k: u64| (u128::from(k) * u128::from(total) / u128::from(count)) as u64;
    at(index.min(count))..at((index + 1).min(count))
}

/// The shards (of `count` over `total` frames) that hold at least one frame of `frames`.
pub fn shards_holding(frames: &[u64], count: u64, total: u64) -> Vec<u64> {
    (0..count)
        .filter(|&i| {
            let r = shard_range(i, count, total);
            frames.iter().any(|f| r.contains(f))
        })
        .collect()
}

/// `Ok` where a process with attributes `ours` would write what the store's maker (`theirs`)
/// did; otherwise what differs, in words.
pub fn same_work(theirs: &Attributes, ours: &Attributes) -> Result<(), String> {
    let same_source = theirs.source == ours.source
        || matches!(
            (
                std::fs::canonicalize(&theirs.source),
                std::fs::canonicalize(&ours.source)
            ),
            (Ok(a), Ok(b)) if a == b
        );
    if !same_source {
        return Err(format!(
            "it reconstructs {}, not {}",
            theirs.source, ours.source
        ));
    }
    if theirs.method != ours.method {
        return Err(format!(
            "it was made by the {} method, not {}",
            theirs.method, ours.method
        ));
    }
    if json(&theirs.calibration) != json(&ours.calibration) {
        return Err("it was made with another calibration".into());
    }
    if json(&theirs.canvas) != json(&ours.canvas) {
        return Err("its canvas differs".into());
    }
    if theirs.direct != ours.direct {
        return Err("the direct method's settings differ".into());
    }
    if theirs.method == "cnn" {
        let key = |a: &Attributes, k: &str| a.cnn.as_ref().and_then(|c| c.get(k)).cloned();
        let theirs_model = key(theirs, MODEL_CRC).filter(|v| !v.is_null());
        if theirs_model.is_none() {
            return Err(
                "its network was trained in its own run and not saved (no --save-model): \
                 a part cannot apply the same one; reconstruct the run whole"
                    .into(),
            );
        }
        if theirs_model != key(ours, MODEL_CRC) {
            return Err("it was made with another network (its CRC-32C differs)".into());
        }
        for k in ["net", "refine_mm"] {
            if key(theirs, k) != key(ours, k) {
                return Err(format!("the CNN's `{k}` differs"));
            }
        }
    }
    Ok(())
}

/// The key of a saved network's CRC-32C in the `cnn` attributes.
pub const MODEL_CRC: &str = "model_crc32c";

/// A value as JSON, for comparing what was read back with what was computed.
fn json<T: serde::Serialize>(v: &T) -> Value {
    serde_json::to_value(v).unwrap_or(Value::Null)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_cover_every_frame_once_and_differ_by_at_most_one() {
        for total in [0u64, 1, 5, 6, 7, 60, 601] {
            for count in [1u64, 2, 3, 4, 7, 10] {
                let ranges: Vec<_> = (0..count).map(|i| shard_range(i, count, total)).collect();
                let all: Vec<u64> = ranges.iter().flat_map(|r| r.clone()).collect();
                assert_eq!(all, (0..total).collect::<Vec<_>>(), "{total}/{count}");
                let lens: Vec<u64> = ranges.iter().map(|r| r.end - r.start).collect();
                let (lo, hi) = (lens.iter().min().unwrap(), lens.iter().max().unwrap());
                assert!(hi - lo <= 1, "{total}/{count}: {lens:?}");
            }
        }
        assert_eq!(shard_range(1, 3, 7), 2..4);
        assert_eq!(shards_holding(&[2, 3], 3, 7), vec![1]);
        assert_eq!(shards_holding(&[0, 6], 3, 7), vec![0, 2]);
    }

    #[test]
    fn shard_and_range_arguments_are_checked() {
        assert_eq!(
            FrameSet::parse_shard("2/3"),
            Ok(FrameSet::Shard { index: 2, count: 3 })
        );
        for bad in ["3/3", "1", "x/3", "1/0", "-1/3"] {
            assert!(FrameSet::parse_shard(bad).is_err(), "{bad}");
        }
        assert_eq!(FrameSet::Range(2..4).frames(6).unwrap(), vec![2, 3]);
        let e = FrameSet::Range(4..8).frames(6).unwrap_err().to_string();
        assert_eq!(e, "frames 4..8 are not inside the run's 0..6");
        let e = FrameSet::Shard { index: 3, count: 3 }
            .frames(6)
            .unwrap_err()
            .to_string();
        assert!(e.contains("shard 3/3 does not exist"), "{e}");
    }
}
