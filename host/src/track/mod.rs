//! Tracking organisms through a reconstruction: finding them in each snapshot
//! ([`segment`], regions holding several split by [`split`], animals on a patterned floor
//! outlined against it by [`floor`]), their pose ([`pose`]), linking them into trajectories by the paper's rule
//! ([`link`]) or by a tracker that keeps identities through crossings, occlusions and the
//! field's edges ([`lap`]), the table of tracks ([`tracks`], on disk [`table`]), `mcam track`'s work ([`run`]),
//! and scoring tracks against the simulator's ground truth ([`evaluate`]).

pub mod evaluate;
pub mod figures;
pub mod floor;
pub mod lap;
pub mod link;
pub mod options;
pub mod pose;
pub mod run;
pub mod segment;
pub mod split;
pub mod table;
pub mod tracks;
pub mod video;
