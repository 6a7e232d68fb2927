//! The bare floor under animals that walk on a patterned one, and their outlines against it.
//!
//! The height map says where an animal is, but its windows smear a body's height past the
//! body's edge, and unevenly for an animal that moved between the instants two cameras'
//! rolling shutters saw it; the composite's colour changes at the edge itself. So, as
//! software for walking flies does (Ctrax: Branson et al. 2009, Nature Methods 6, a
//! per-pixel background model), each pixel's colour on the bare floor is learned from the
//! video, here from the snapshots in which the heights put no animal within
//! [`REACH_MM`] of it, and an animal's outline is where the composite departs from that floor
//! by more than [`DEPARTURE_SIGMAS`] times the floor's own variation between snapshots.
//! Where a pixel was never seen bare (an animal that hardly moved), its floor is unknown and
//! the heights' cut stands there.

use super::segment::Snapshot;

/// How far past a height region its outline is sought, and how near an animal's heights a
/// pixel is not taken as bare floor, mm (the height windows' reach on the simulated flies at
/// 2x: their regions overhang the bodies by about 0.2 mm).
pub const REACH_MM: f64 = 0.3;

/// A pixel belongs to an animal where its colour departs from the floor's by more than this
/// many times the floor's typical standard deviation between snapshots.
pub const DEPARTURE_SIGMAS: f64 = 5.0;

/// The fewest bare snapshots for a pixel's floor to be known.
pub const MIN_BARE: u16 = 3;

/// The least share of a height region its outline must keep to replace it (less: the floor
/// there looks like the animal, and the heights' cut is kept).
pub const MIN_KEPT: f64 = 0.3;

/// The floor a video's animals walk on, learned from its snapshots.
#[derive(Debug, Clone, PartialEq)]
pub struct Floor {
    /// Mean RGB of each pixel on the bare floor, 0..1 (NaN where fewer than [`MIN_BARE`]
    /// snapshots saw it bare).
    rgb: Vec<f32>,
    /// The floor's typical standard deviation between snapshots (the median over the pixels
    /// of each's RMS over the channels).
    spread: f64,
    /// The reach, pixels.
    reach: usize,
}

/// The running sums a [`Floor`] is learned from ([`Learning::add`] each snapshot, then
/// [`Learning::finish`]).
#[derive(Debug)]
pub struct Learning {
    sum: Vec<[f32; 3]>,
    square: Vec<f32>,
    count: Vec<u16>,
    gate_mm: f64,
    reach: usize,
}

impl Learning {
    /// Start learning a floor of `pixels` pixels: a pixel is bare in a snapshot where it has
    /// a height and no height above `gate_mm` lies within `reach` pixels (a square).
    pub fn new(pixels: usize, gate_mm: f64, reach: usize) -> Self {
        Self {
            sum: vec![[0.0; 3]; pixels],
            square: vec![0.0; pixels],
            count: vec![0; pixels],
            gate_mm,
            reach,
        }
    }

    /// Take in one snapshot.
    pub fn add(&mut self, s: &Snapshot<'_>) {
        let (w, h) = (s.canvas.width, s.canvas.height);
        let n = self.count.len();
        if s.height.len() < n || s.rgb.len() < 3 * n || w * h != n {
            return;
        }
        let raised: Vec<bool> = s
            .height
            .iter()
            .map(|&v| f64::from(v) > self.gate_mm)
            .collect();
        let near = recon::image::dilate(&raised, w, h, self.reach);
        for (k, px) in s.rgb.chunks_exact(3).take(n).enumerate() {
            if near[k] || !s.height[k].is_finite() || self.count[k] == u16::MAX {
                continue;
            }
            for (sum, v) in self.sum[k].iter_mut().zip(px) {
                *sum += v;
            }
            self.square[k] += px.iter().map(|v| v * v).sum::<f32>();
            self.count[k] += 1;
        }
    }

    /// The floor, `None` where no pixel was seen bare [`MIN_BARE`] times.
    pub fn finish(self) -> Option<Floor> {
        let mut rgb = vec![f32::NAN; 3 * self.count.len()];
        let mut sds = Vec::new();
        for (k, &n) in self.count.iter().enumerate() {
            if n < MIN_BARE {
                continue;
            }
            let f = f32::from(n);
            let mean = self.sum[k].map(|s| s / f);
            rgb[3 * k..3 * k + 3].copy_from_slice(&mean);
            let var = self.square[k] / (3.0 * f) - mean.iter().map(|m| m * m).sum::<f32>() / 3.0;
            // The sample variance (n - 1), as each pixel's spread between snapshots.
            sds.push((f64::from(var.max(0.0)) * f64::from(n) / f64::from(n - 1)).sqrt());
        }
        let spread = super::segment::median(&mut sds)?;
        Some(Floor {
            rgb,
            spread,
            reach: self.reach,
        })
    }
}

impl Floor {
    /// The floor's typical standard deviation between snapshots (RMS over the channels).
    pub fn spread(&self) -> f64 {
        self.spread
    }

    /// The share of the pixels whose floor is known.
    pub fn known(&self) -> f64 {
        let n = self.rgb.len() / 3;
        let known = (0..n).filter(|&k| self.rgb[3 * k].is_finite()).count();
        known as f64 / n.max(1) as f64
    }

    /// How far pixel `k` of `rgb` departs from the floor (RMS over the channels), `None`
    /// where the floor there is unknown.
    fn departure(&self, rgb: &[f32], k: usize) -> Option<f64> {
        let floor = self.rgb.get(3 * k..3 * k + 3)?;
        let px = rgb.get(3 * k..3 * k + 3)?;
        if !floor[0].is_finite() {
            return None;
        }
        let ss: f32 = floor.iter().zip(px).map(|(f, p)| (p - f) * (p - f)).sum();
        Some(f64::from(ss / 3.0).sqrt())
    }

    /// The outlines of the height regions `regions` (pixel indices) of snapshot `s`: each
    /// region's pixels, and those within the reach that are nearer to it than to another
    /// region, where the colour departs from the floor (where the floor is unknown, the
    /// region's own pixels). A region whose outline keeps less than [`MIN_KEPT`] of it stays
    /// as it was; outlines that touch are one region.
    pub fn outline(&self, s: &Snapshot<'_>, regions: Vec<Vec<usize>>) -> Vec<Vec<usize>> {
        let (w, h) = (s.canvas.width, s.canvas.height);
        let n = w * h;
        if self.rgb.len() != 3 * n || s.rgb.len() < 3 * n || s.views.len() < n {
            return regions;
        }
        // Each region's reach, nearest first: a breadth-first spread over the 8 neighbours,
        // layer by layer (the chessboard distance), the first region to arrive taking a pixel.
        let mut label = vec![0u32; n];
        for (i, r) in regions.iter().enumerate() {
            for &k in r {
                label[k] = i as u32 + 1;
            }
        }
        let mut members: Vec<Vec<usize>> = regions.clone();
        let mut frontier: Vec<usize> = regions.iter().flatten().copied().collect();
        for _ in 0..self.reach {
            let mut next = Vec::new();
            for &k in &frontier {
                let (x, y) = ((k % w) as isize, (k / w) as isize);
                for (dx, dy) in NEIGHBOURS {
                    let (nx, ny) = (x + dx, y + dy);
                    if nx < 0 || ny < 0 || nx >= w as isize || ny >= h as isize {
                        continue;
                    }
                    let m = ny as usize * w + nx as usize;
                    if label[m] == 0 && s.views[m] > 0 {
                        label[m] = label[k];
                        members[label[k] as usize - 1].push(m);
                        next.push(m);
                    }
                }
            }
            frontier = next;
        }
        let cut = DEPARTURE_SIGMAS * self.spread;
        let outlines: Vec<Vec<usize>> = regions
            .into_iter()
            .zip(members)
            .map(|(region, mine)| {
                let own = region.len();
                let kept: Vec<usize> = mine
                    .iter()
                    .enumerate()
                    .filter(|&(i, &k)| match self.departure(s.rgb, k) {
                        Some(d) => d > cut,
                        None => i < own,
                    })
                    .map(|(_, &k)| k)
                    .collect();
                if (kept.len() as f64) < MIN_KEPT * own as f64 {
                    region
                } else {
                    kept
                }
            })
            .collect();
        join_touching(outlines, &mut label, w, h)
    }
}

/// `outlines` with those that touch (4-connected) joined into one, in the order of each
/// group's first; `label` (the image's size) is overwritten. Two animals one over the other
/// can rise out of the heights as two regions whose outlines are one body against the floor:
/// divided by the regions' reach they are cut across both bodies, joined they are one region
/// that the splitting ([`super::split`]) divides along each.
fn join_touching(
    outlines: Vec<Vec<usize>>,
    label: &mut [u32],
    w: usize,
    h: usize,
) -> Vec<Vec<usize>> {
    label.fill(0);
    for (i, o) in outlines.iter().enumerate() {
        for &k in o {
            label[k] = i as u32 + 1;
        }
    }
    // Union-find over the outlines, by their touching pixels.
    let mut parent: Vec<usize> = (0..outlines.len()).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for o in &outlines {
        for &k in o {
            let a = label[k] as usize - 1;
            let (x, y) = (k % w, k / w);
            for m in [(x + 1 < w).then_some(k + 1), (y + 1 < h).then_some(k + w)]
                .into_iter()
                .flatten()
            {
                if label[m] != 0 && label[m] as usize - 1 != a {
                    let (ra, rb) = (
                        root(&mut parent, a),
                        root(&mut parent, label[m] as usize - 1),
                    );
                    parent[ra.max(rb)] = ra.min(rb);
                }
            }
        }
    }
    let mut joined: Vec<Vec<usize>> = Vec::new();
    let mut slot = vec![usize::MAX; outlines.len()];
    for (i, o) in outlines.into_iter().enumerate() {
        let r = root(&mut parent, i);
        if slot[r] == usize::MAX {
            slot[r] = joined.len();
            joined.push(o);
        } else {
            joined[slot[r]].extend(o);
        }
    }
    joined
}

/// The 8 neighbours of a pixel.
const NEIGHBOURS: [(isize, isize); 8] = [
    (-1, -1),
    (0, -1),
    (1, -1),
    (-1, 0),
    (1, 0),
    (-1, 1),
    (0, 1),
    (1, 1),
];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::track::segment::{Channel, SegmentConfig, detect};
    use recon::canvas::Canvas;

    /// Uniform noise in 0..1, the same for the same `k`.
    fn noise(k: u64) -> f32 {
        let mut x = k.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xD1B5_4A32_D192_ED03;
        x ^= x >> 31;
        x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
        x ^= x >> 29;
        (x % 1_000_001) as f32 / 1_000_000.0
    }

    /// A 6 x 2.4 mm field at 20 um of a patterned floor (0.25..0.95, sensor noise of 0.01)
    /// and a dark ellipsoid 1.2 mm long and 0.5 mm wide along +x centred at `(x, 0)`, whose
    /// heights (0.8 mm) the reconstruction smears 0.12 mm past its outline and shifts 0.12
    /// mm forward, as a fly that moved between two cameras' instants is read.
    struct World {
        canvas: Canvas,
        rgb: Vec<f32>,
        height: Vec<f32>,
        views: Vec<u8>,
    }

    impl World {
        fn at(x_mm: f64, snapshot: u64) -> Self {
            let canvas = Canvas {
                x0: -3.0,
                y0: -1.2,
                pixel_mm: 0.02,
                width: 300,
                height: 120,
            };
            let n = canvas.width * canvas.height;
            let inside = |x: f64, y: f64, grow: f64| {
                let (u, v) = ((x - x_mm) / (0.6 + grow), y / (0.25 + grow));
                u * u + v * v <= 1.0
            };
            let mut rgb = vec![0f32; 3 * n];
            let mut height = vec![0f32; n];
            for k in 0..n {
                let (x, y) = canvas.center(k % canvas.width, k / canvas.width);
                for c in 0..3 {
                    let floor = 0.25 + 0.7 * noise(3 * k as u64 + c as u64);
                    let sensor =
                        0.02 * (noise(1_000_003 * (snapshot + 1) + 3 * k as u64 + c as u64) - 0.5);
                    rgb[3 * k + c] = if inside(x, y, 0.0) { 0.18 } else { floor } + sensor;
                }
                if inside(x - 0.12, y, 0.12) {
                    height[k] = 0.8;
                }
            }
            Self {
                canvas,
                rgb,
                height,
                views: vec![2; n],
            }
        }

        fn snapshot<'a>(&'a self, floor: Option<&'a Floor>) -> Snapshot<'a> {
            Snapshot {
                canvas: &self.canvas,
                rgb: &self.rgb,
                height: &self.height,
                views: &self.views,
                floor,
            }
        }
    }

    fn config() -> SegmentConfig {
        SegmentConfig {
            channel: Channel::Height,
            threshold: 0.4,
            low_threshold: 0.4,
            min_area_mm2: 0.1,
            eyes: false,
            single_area_mm2: None,
            single_length_mm: None,
        }
    }

    /// The learned floor, from `worlds`.
    fn learn(worlds: &[World]) -> Option<Floor> {
        let mut learning = Learning::new(300 * 120, 0.1, 15);
        for w in worlds {
            learning.add(&w.snapshot(None));
        }
        learning.finish()
    }

    /// An animal walking across the field: the floor is learned where it is not, and its
    /// outline against that floor puts its centre within a pixel of the truth, where the
    /// heights' cut is 0.12 mm (six pixels) ahead.
    #[test]
    fn the_outline_against_the_floor_finds_the_body_the_heights_smear() {
        let xs: Vec<f64> = (0..22).map(|i| -2.2 + 0.2 * i as f64).collect();
        let worlds: Vec<World> = xs
            .iter()
            .enumerate()
            .map(|(i, &x)| World::at(x, i as u64))
            .collect();
        let floor = learn(&worlds).expect("a floor");
        // Sensor noise of 0.02 uniform: a standard deviation of 0.0058.
        assert!(
            (0.004..0.008).contains(&floor.spread()),
            "spread {}",
            floor.spread()
        );
        assert!(floor.known() > 0.9, "known {}", floor.known());
        for (w, &x) in worlds.iter().zip(&xs).skip(7).take(8) {
            let plain = detect(&w.snapshot(None), &config()).detections;
            let outlined = detect(&w.snapshot(Some(&floor)), &config()).detections;
            assert_eq!((plain.len(), outlined.len()), (1, 1));
            let (p, o) = (plain[0].position_mm, outlined[0].position_mm);
            assert!(
                (p[0] - x - 0.12).abs() < 0.02,
                "heights' cut at {p:?} for {x}"
            );
            assert!(
                (o[0] - x).abs() < 0.02 && o[1].abs() < 0.02,
                "outline at {o:?} for {x}"
            );
            // The length is the 2nd to 98th percentile of the extent: 0.88 of an ellipse's.
            let length = outlined[0].length_mm;
            assert!((length - 0.88 * 1.2).abs() < 0.03, "length {length}");
            assert!(plain[0].length_mm > length + 0.15, "{}", plain[0].length_mm);
            assert!((outlined[0].area_mm2 - std::f64::consts::PI * 0.6 * 0.25).abs() < 0.05);
        }
    }

    /// Where an animal never moved off a pixel, that pixel's floor is unknown and the heights'
    /// cut stands there: an animal at rest is found where the heights put it.
    #[test]
    fn an_animal_at_rest_keeps_the_heights_cut() {
        let worlds: Vec<World> = (0..8).map(|i| World::at(0.3, i)).collect();
        let floor = learn(&worlds).expect("a floor");
        assert!(floor.known() < 0.97, "known {}", floor.known());
        let w = &worlds[3];
        let plain = detect(&w.snapshot(None), &config()).detections;
        let outlined = detect(&w.snapshot(Some(&floor)), &config()).detections;
        assert_eq!(plain.len(), 1);
        assert_eq!(outlined.len(), 1);
        assert!((plain[0].position_mm[0] - outlined[0].position_mm[0]).abs() < 1e-9);
        assert!((plain[0].area_mm2 - outlined[0].area_mm2).abs() < 1e-9);
    }

    /// A floor is learned only from bare pixels: none where every snapshot is covered.
    #[test]
    fn no_floor_where_nothing_was_bare() {
        let mut w = World::at(0.0, 0);
        w.height.fill(1.0);
        let mut learning = Learning::new(300 * 120, 0.1, 2);
        for _ in 0..5 {
            learning.add(&w.snapshot(None));
        }
        assert!(learning.finish().is_none());
    }
}
