//! The contrast descriptor m of an image (paper eq. 28, in its gradient-energy form) and the
//! camera's noise under it. The derivation is in `docs/contrast-descriptor.md`.
//!
//! **The descriptor.** m² = Σ wᵢ |∇I|ᵢ² / (A∞² Σ wᵢ) over the non-sky pixels: the weighted
//! mean *squared* gradient (the gradient energy), wᵢ the pixel's Lambertian confidence
//! (eq. 27's r, clamped to [0, 1]: negative correlation is no evidence of a Lambertian
//! surface), |∇I| the Sobel gradient (each component divided by 8, so a unit step between
//! neighbours gives 1 grey level per pixel; Sobel's [1 2 1] cross-smoothing is the light
//! pre-smoothing) and A∞ the sky intensity (the median of the unsaturated sky pixels).
//! Dividing by A∞ makes m independent of the camera's gain and of the illumination (eq. 5).
//! m is the root of that mean: an RMS contrast, in the units of eq. 28's mean contrast.
//!
//! **Why energy: an exact noise model.** With the image I = s + n, n zero-mean noise
//! independent of the scene s, E|∇s + ∇n|² = |∇s|² + E|∇n|² holds exactly, pixel by pixel,
//! whatever the signal-to-noise ratio; the mean |∇I| of the paper has no such identity
//! ((mean |g|)² ≠ mean |g|²), so taking a floor out of it is biased in fog, where it matters.
//! So the scene's own contrast is m_s = √(max(m² − f², 0)) with f² the noise energy E|∇n|²/A∞².
//!
//! **The noise energy, measured at the descriptor's own scale.** f² is measured on the same
//! image with the same operator, where the scene has no structure: the sky. The sky mask's
//! interior (pixels whose 3 × 3 neighbourhood is all sky and unsaturated) is cut in tiles of
//! [`NOISE_TILE`]² pixels; a tile's mean gradient energy is the noise's (plus the sky's own
//! smooth gradient, negligible under a derivative, and any cloud or mountain edge). Tiles
//! above the median by more than [`TEXTURE_MADS`] robust standard deviations are textured
//! (clouds, a mountain beyond the model taken for sky) and left out; f² is the mean of the
//! others. Whatever the camera did to its noise — JPEG's removal of high frequencies, its
//! blocking, demosaicing, denoising — the sky went through it too, so the estimate needs no
//! model of the noise's spectrum (Immerkær's σ of white noise does, and is biased low on JPEG).
//! Without enough sky ([`MIN_SKY_TILES`] tiles) f² falls back to white noise of Immerkær's σ:
//! E|∇n|² = 2 · (1² + 2² + 1²) · 2/64 σ² = 0.375 σ² ([`NOISE_ENERGY_PER_VARIANCE`]).
//!
//! **Saturation.** Clipped pixels have no noise and no contrast: pixels at or above the
//! saturation level are left out of A∞, of the noise tiles, and — with their 3 × 3
//! neighbours — of the descriptor. The level is set (`--saturation`), or found in the series
//! ([`series_saturation`]: the same histogram spike at the top level, [`top_spike`], in most
//! images — a clip level stays put while a bright, flat fog sky moves with the exposure), or
//! detected per image at full scale only ([`Saturation::Detect`]).

/// E|∇n|² per unit noise variance for white noise (Sobel ÷ 8, both components).
pub const NOISE_ENERGY_PER_VARIANCE: f64 = 0.375;

/// Side of the sky tiles the noise energy is measured on, pixels.
pub const NOISE_TILE: usize = 16;

/// A tile is used when at least this many of its pixels are clean sky interior.
const MIN_TILE_PIXELS: usize = NOISE_TILE * NOISE_TILE / 4;

/// Fewer usable sky tiles than this: the noise falls back to Immerkær's white-noise σ.
pub const MIN_SKY_TILES: usize = 8;

/// Tiles above the median tile energy by more than this many robust standard deviations
/// (1.4826 MAD) are textured, not noise.
pub const TEXTURE_MADS: f64 = 3.0;

/// The top grey level is a saturation spike when it holds at least this fraction of the
/// pixels …
const SPIKE_MIN_FRACTION: f64 = 5e-4;
/// … and this many times the mean count of the [`SPIKE_NEIGHBOURS`] levels below it.
const SPIKE_RATIO: f64 = 4.0;
const SPIKE_NEIGHBOURS: usize = 5;

/// How the noise energy of an image was measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NoiseSource {
    /// On this many untextured sky tiles (of `tiles` usable ones).
    Sky {
        /// Tiles averaged.
        used: usize,
        /// Usable tiles (enough clean sky interior).
        tiles: usize,
    },
    /// White noise of Immerkær's σ (grey levels), for want of sky.
    WhiteNoise {
        /// σ, in the image's grey levels.
        sigma: f64,
    },
}

/// The descriptor of one image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Descriptor {
    /// m: the RMS gradient over A∞ (noise included), √ of the weighted gradient energy.
    pub m: f64,
    /// The noise floor f: √ of the noise's gradient energy over A∞², same units as m.
    pub noise_floor: f64,
    /// The sky intensity A∞ (median of the unsaturated sky pixels), grey levels.
    pub sky_intensity: f64,
    /// The weighted mean grey level of the measured pixels.
    pub scene_intensity: f64,
    /// How `noise_floor` was measured.
    pub noise: NoiseSource,
    /// Textured sky tiles left out of the noise, and the box `[x0, y0, x1, y1)` holding them.
    pub textured_sky: (usize, Option<[usize; 4]>),
    /// The saturation level used (grey levels), if any.
    pub saturation_level: Option<f32>,
    /// Weighted pixels left out because they or a neighbour are saturated.
    pub saturated_pixels: usize,
}

impl Descriptor {
    /// The scene's own contrast with the noise taken out: √(max(m² − f², 0)) — exact in
    /// expectation for the gradient energy (module documentation).
    pub fn scene_contrast(&self) -> f64 {
        (self.m * self.m - self.noise_floor * self.noise_floor)
            .max(0.0)
            .sqrt()
    }
}

/// Why a descriptor cannot be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ContrastError {
    /// Image, weights and sky mask differ in size.
    #[error("image of {pixels} pixels but {weights} weights and {sky} sky-mask entries")]
    SizeMismatch {
        /// Image pixels.
        pixels: usize,
        /// Weight count.
        weights: usize,
        /// Sky mask entries.
        sky: usize,
    },
    /// No sky pixel, or a sky too dark to normalise by.
    #[error("the sky region is empty or black (A∞ = {0}): cannot normalise the contrast")]
    NoSky(f64),
    /// No pixel carries weight.
    #[error("no non-sky pixel has a positive Lambertian weight")]
    NoWeight,
    /// Every weighted pixel is saturated or next to a saturated one.
    #[error("all {0} weighted pixels are saturated or next to a saturated pixel")]
    AllSaturated(usize),
}

/// The Sobel gradient energy (÷ 8 per component) of a row from the rows above and below it,
/// into `out` (0 at the row's two ends).
fn row_energy(up: &[f32], row: &[f32], down: &[f32], out: &mut [f32]) {
    let n = row.len();
    out[0] = 0.0;
    out[n - 1] = 0.0;
    // Shifted views of equal length, so that the loop has no bounds checks and vectorises.
    let m = n - 2;
    let (u0, u1, u2) = (&up[..m], &up[1..m + 1], &up[2..]);
    let (r0, r2) = (&row[..m], &row[2..]);
    let (d0, d1, d2) = (&down[..m], &down[1..m + 1], &down[2..]);
    let out = &mut out[1..m + 1];
    for k in 0..m {
        let gx = (u2[k] + 2.0 * r2[k] + d2[k]) - (u0[k] + 2.0 * r0[k] + d0[k]);
        let gy = (d0[k] + 2.0 * d1[k] + d2[k]) - (u0[k] + 2.0 * u1[k] + u2[k]);
        out[k] = (gx * gx + gy * gy) * (1.0 / 64.0);
    }
}

/// Σ w·e, Σ w and Σ w·level over a row, in eight f32 lanes (so that the compiler vectorises
/// the sums; a row of a few thousand pixels keeps f32's relative error near 10⁻⁶) added up in
/// f64.
fn weighted_sums(weight: &[f32], energy: &[f32], levels: &[f32]) -> [f64; 3] {
    const LANES: usize = 8;
    let (mut n, mut d, mut l) = ([0.0f32; LANES], [0.0f32; LANES], [0.0f32; LANES]);
    let chunks = weight
        .chunks_exact(LANES)
        .zip(energy.chunks_exact(LANES))
        .zip(levels.chunks_exact(LANES));
    for ((w, e), v) in chunks {
        for k in 0..LANES {
            n[k] += w[k] * e[k];
            d[k] += w[k];
            l[k] += w[k] * v[k];
        }
    }
    let tail = weight.len() - weight.len() % LANES;
    let mut out = [0.0f64; 3];
    for k in 0..LANES {
        out[0] += f64::from(n[k]);
        out[1] += f64::from(d[k]);
        out[2] += f64::from(l[k]);
    }
    for i in tail..weight.len() {
        out[0] += f64::from(weight[i] * energy[i]);
        out[1] += f64::from(weight[i]);
        out[2] += f64::from(weight[i] * levels[i]);
    }
    out
}

/// Sobel gradient energy |∇I|² (÷ 8 per component) at every interior pixel (borders 0),
/// row-major, in squared grey levels per pixel.
pub fn gradient_energy(image: &[f32], width: usize, height: usize) -> Vec<f32> {
    let mut g = vec![0.0f32; image.len()];
    if width < 3 || height < 3 {
        return g;
    }
    for y in 1..height - 1 {
        let at = y * width;
        row_energy(
            &image[at - width..at],
            &image[at..at + width],
            &image[at + width..at + 2 * width],
            &mut g[at..at + width],
        );
    }
    g
}

/// Noise σ of an image (grey levels) by Immerkær's Laplacian-difference method, robust to
/// edges: σ = √(π/2) · mean|N * I| / 6 with N = [1 −2 1; −2 4 −2; 1 −2 1], the 10 % strongest
/// responses (edges) left out and the mean rescaled for the truncation. It assumes white
/// noise; it is the fallback when an image has too little sky to measure the noise on.
/// 0 for images smaller than 3 × 3.
pub fn noise_sigma(image: &[f32], width: usize, height: usize) -> f64 {
    if width < 3 || height < 3 {
        return 0.0;
    }
    let mut responses = Vec::with_capacity((width - 2) * (height - 2));
    for y in 1..height - 1 {
        for x in 1..width - 1 {
            let p = |dx: isize, dy: isize| {
                image[(y as isize + dy) as usize * width + (x as isize + dx) as usize]
            };
            let n = p(-1, -1) - 2.0 * p(0, -1) + p(1, -1) - 2.0 * p(-1, 0) + 4.0 * p(0, 0)
                - 2.0 * p(1, 0)
                + p(-1, 1)
                - 2.0 * p(0, 1)
                + p(1, 1);
            responses.push(n.abs());
        }
    }
    // Keep the 90 % weakest responses: the strongest are edges, not noise.
    let keep = (responses.len() * 9 / 10).max(1);
    responses.select_nth_unstable_by(keep - 1, f32::total_cmp);
    let mean = responses[..keep].iter().map(|&r| f64::from(r)).sum::<f64>() / keep as f64;
    // For |X| with X ~ N(0, s²), the mean of |X| below its 90th percentile q = 1.6449 s is
    // s √(2/π) (1 − e^(−q²/2s²)) / 0.9; its ratio to the full mean s √(2/π) is
    // (1 − e^(−1.35288)) / 0.9 = 0.82387.
    const TRUNCATED_MEAN_RATIO: f64 = 0.823_87;
    // N has Σ coefficients² = 36, so N * noise has σ_N = 6 σ; mean|·| = σ_N √(2/π).
    (std::f64::consts::FRAC_PI_2).sqrt() * mean / TRUNCATED_MEAN_RATIO / 6.0
}

/// The level of a spike at the top of an image's histogram (on 256 levels of full scale,
/// images in [0, 1]): at least 0.05 % of the pixels at the top level and 4 times the mean
/// count of the 5 levels below. A clipped sky or highlight makes such a spike (at 255, or at
/// 235 for a video-range camera), and so may a flat, noiseless fog sky that happens to be the
/// brightest thing in the image — which is why a spike below full scale is taken for
/// saturation only when a series shows it at the same level ([`series_saturation`]). The
/// level returned is the lower edge of that top bin.
pub fn top_spike(image: &[f32]) -> Option<f32> {
    spike_of(&histogram(image), image.len())
}

/// Counts of `values` (in [0, 1]) on 256 levels.
fn histogram(values: &[f32]) -> [usize; 256] {
    let mut counts = [0usize; 256];
    for &v in values {
        // NaN saturates to 0 in the cast.
        counts[(v.clamp(0.0, 1.0) * 255.0 + 0.5) as usize] += 1;
    }
    counts
}

/// [`top_spike`] of a histogram of `total` pixels.
fn spike_of(counts: &[usize; 256], total: usize) -> Option<f32> {
    let top = counts.iter().rposition(|&c| c > 0)?;
    if top < SPIKE_NEIGHBOURS {
        return None;
    }
    let below =
        counts[top - SPIKE_NEIGHBOURS..top].iter().sum::<usize>() as f64 / SPIKE_NEIGHBOURS as f64;
    let spike = counts[top] as f64;
    (spike >= SPIKE_MIN_FRACTION * total as f64 && spike > SPIKE_RATIO * below)
        .then(|| (top as f32 - 0.5) / 255.0)
}

/// Spikes at or above this level (the top two of 256) are saturation on their own.
pub const FULL_SCALE_SPIKE: f32 = 253.5 / 255.0;

/// The saturation level of one image: a [`top_spike`] at full scale. Only the top levels'
/// counts matter, so only pixels within [`SPIKE_NEIGHBOURS`] levels of full scale are binned
/// (one comparison per pixel: this runs on every image estimated).
pub fn detect_saturation(image: &[f32]) -> Option<f32> {
    let floor = (254.5 - SPIKE_NEIGHBOURS as f32 - 1.0) / 255.0;
    // A counting pass first (it vectorises): most images have no pixel that bright.
    if image.iter().filter(|&&v| v >= floor).count() == 0 {
        return None;
    }
    let top: Vec<f32> = image.iter().copied().filter(|&v| v >= floor).collect();
    spike_of(&histogram(&top), image.len()).filter(|&level| level >= FULL_SCALE_SPIKE)
}

/// The saturation level of a series from the [`top_spike`] of some of its images: the most
/// common spike level, when more than half of the images (and at least 5) have a spike there.
pub fn series_saturation(spikes: &[Option<f32>]) -> Option<f32> {
    let mut counts = std::collections::BTreeMap::<i32, usize>::new();
    for level in spikes.iter().flatten() {
        *counts.entry((level * 255.0).round() as i32).or_default() += 1;
    }
    let (&level, &count) = counts.iter().max_by_key(|(_, &c)| c)?;
    (count >= 5 && 2 * count > spikes.len()).then_some(level as f32 / 255.0)
}

/// Sky pixels the median A∞ is taken over, at most (every k-th of them beyond): the median of
/// 65 536 samples has a standard error of 1.2533 σ / √65 536 ≈ 0.005 σ, σ the sky pixels' spread.
pub const SKY_MEDIAN_SAMPLES: usize = 65_536;

/// Indices of at most [`SKY_MEDIAN_SAMPLES`] pixels of `sky`, evenly spread over them.
fn sky_samples(sky: &[bool]) -> Vec<u32> {
    let count = sky.iter().filter(|&&s| s).count();
    let step = count.div_ceil(SKY_MEDIAN_SAMPLES).max(1);
    (0..sky.len() as u32)
        .filter(|&i| sky[i as usize])
        .step_by(step)
        .collect()
}

/// Median of the sky pixels `samples` (indices) below `saturation` (all of them when every one
/// is saturated), `None` without any.
pub fn sky_intensity(image: &[f32], samples: &[u32], saturation: Option<f32>) -> Option<f64> {
    let below = |p: f32| saturation.is_none_or(|s| p < s);
    let mut v: Vec<f32> = samples
        .iter()
        .map(|&i| image[i as usize])
        .filter(|&p| below(p))
        .collect();
    if v.is_empty() {
        v = samples.iter().map(|&i| image[i as usize]).collect();
    }
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    v.select_nth_unstable_by(mid, f32::total_cmp);
    Some(f64::from(v[mid]))
}

/// Whether an image's saturation is detected per image or set once for the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Saturation {
    /// [`detect_saturation`] on each image (full-scale spikes only).
    Detect,
    /// Grey levels (in [0, 1]) at or above this are saturated.
    Level(f32),
}

/// The pixels the descriptor averages over and their weights, fixed for a camera: built once
/// from the Lambertian map, the depth map and the sky mask, then applied to every image.
#[derive(Debug, Clone, PartialEq)]
pub struct Weights {
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// Per pixel: its weight in [0, 1] (0 = not counted).
    pub weight: Vec<f32>,
    /// Per pixel: in the sky region (where A∞ and the noise are measured).
    pub sky: Vec<bool>,
    /// Per pixel: its 3 × 3 neighbourhood is all sky, off the border (where the noise is
    /// measured), as 1 or 0; derived from `sky`.
    sky_interior: Vec<f32>,
    /// Per row: whether it has a weighted pixel, and a sky-interior pixel; derived.
    active_rows: Vec<(bool, bool)>,
    /// The sky pixels A∞'s median is taken over ([`SKY_MEDIAN_SAMPLES`]); derived from `sky`.
    sky_samples: Vec<u32>,
    /// How saturated pixels are found.
    pub saturation: Saturation,
}

impl Weights {
    /// Weights from the Lambertian confidence `lambertian` (r of eq. 27; below `threshold`, or
    /// NaN, counts 0; above, r clamped to 1), kept only where the depth map has a surface
    /// (`range` finite) and no sky pixel is among the 3 × 3 neighbours (a skyline gradient is
    /// sky against ground, not a Lambertian contrast), and off the image border (no Sobel
    /// gradient there). Saturation is detected per image.
    pub fn new(
        width: usize,
        height: usize,
        lambertian: &[f32],
        range: &[f32],
        sky: &[bool],
        threshold: f32,
    ) -> Result<Weights, ContrastError> {
        let n = width * height;
        if lambertian.len() != n || range.len() != n || sky.len() != n {
            return Err(ContrastError::SizeMismatch {
                pixels: n,
                weights: lambertian.len().min(range.len()),
                sky: sky.len(),
            });
        }
        let mut weight = vec![0.0f32; n];
        for y in 1..height.saturating_sub(1) {
            for x in 1..width.saturating_sub(1) {
                let i = y * width + x;
                let r = lambertian[i];
                if !(r >= threshold && r > 0.0 && range[i].is_finite()) {
                    continue;
                }
                let near_sky =
                    (y - 1..=y + 1).any(|yy| (x - 1..=x + 1).any(|xx| sky[yy * width + xx]));
                if !near_sky {
                    weight[i] = r.min(1.0);
                }
            }
        }
        if !weight.iter().any(|&w| w > 0.0) {
            return Err(ContrastError::NoWeight);
        }
        if !sky.iter().any(|&s| s) {
            return Err(ContrastError::NoSky(0.0));
        }
        Ok(Weights {
            width,
            height,
            weight,
            sky_interior: interior(sky, width, height),
            active_rows: Vec::new(),
            sky_samples: sky_samples(sky),
            sky: sky.to_vec(),
            saturation: Saturation::Detect,
        }
        .with_active_rows())
    }

    /// The weights with their row flags computed.
    fn with_active_rows(mut self) -> Weights {
        self.active_rows = (0..self.height)
            .map(|y| {
                let at = y * self.width..(y + 1) * self.width;
                (
                    self.weight[at.clone()].iter().any(|&w| w > 0.0),
                    self.sky_interior[at].iter().any(|&s| s > 0.0),
                )
            })
            .collect();
        self
    }

    /// Measures A∞ and the noise on the rectangle `[x0, y0, x1, y1)` (pixels) instead of the
    /// sky mask — a patch of sky the user trusts, or of a distant uniform surface; the weights
    /// stay as they are (pixels next to the sky mask keep no weight).
    pub fn with_sky_region(
        mut self,
        [x0, y0, x1, y1]: [usize; 4],
    ) -> Result<Weights, ContrastError> {
        if !(x0 < x1 && y0 < y1 && x1 <= self.width && y1 <= self.height) {
            return Err(ContrastError::NoSky(0.0));
        }
        self.sky = (0..self.width * self.height)
            .map(|i| (x0..x1).contains(&(i % self.width)) && (y0..y1).contains(&(i / self.width)))
            .collect();
        self.sky_interior = interior(&self.sky, self.width, self.height);
        self.sky_samples = sky_samples(&self.sky);
        Ok(self.with_active_rows())
    }

    /// The same weights with saturation found by `saturation`.
    pub fn with_saturation(self, saturation: Saturation) -> Weights {
        Weights { saturation, ..self }
    }

    /// Σ wᵢ.
    pub fn total(&self) -> f64 {
        self.weight.iter().map(|&w| f64::from(w)).sum()
    }
}

/// The noise energy measured on sky tiles.
struct SkyNoise {
    /// Mean gradient energy of the untextured tiles.
    energy: f64,
    /// Tiles averaged.
    used: usize,
    /// Usable tiles.
    tiles: usize,
    /// Textured tiles, and the box holding them.
    textured: (usize, Option<[usize; 4]>),
}

/// 1 on pixels whose 3 × 3 neighbourhood is all `mask`, off the image border; 0 elsewhere.
fn interior(mask: &[bool], width: usize, height: usize) -> Vec<f32> {
    let mut out = vec![0.0; mask.len()];
    for y in 1..height.saturating_sub(1) {
        for x in 1..width.saturating_sub(1) {
            if (y - 1..=y + 1).all(|yy| (x - 1..=x + 1).all(|xx| mask[yy * width + xx])) {
                out[y * width + x] = 1.0;
            }
        }
    }
    out
}

/// Pixels with a pixel at or above `level` in their 3 × 3 neighbourhood (a separable maximum).
fn near_saturated(image: &[f32], width: usize, height: usize, level: f32) -> Vec<bool> {
    let at: Vec<bool> = image.iter().map(|&v| v >= level).collect();
    let mut rows = vec![false; at.len()];
    for y in 0..height {
        let row = &at[y * width..(y + 1) * width];
        for x in 0..width {
            rows[y * width + x] = row[x.saturating_sub(1)..(x + 2).min(width)]
                .iter()
                .any(|&b| b);
        }
    }
    let mut out = vec![false; at.len()];
    for y in 0..height {
        for x in 0..width {
            out[y * width + x] =
                (y.saturating_sub(1)..(y + 2).min(height)).any(|yy| rows[yy * width + x]);
        }
    }
    out
}

/// Per-tile sums of the gradient energy of clean sky pixels.
struct SkyTiles {
    columns: usize,
    sum: Vec<f64>,
    count: Vec<usize>,
}

impl SkyTiles {
    fn new(width: usize, height: usize) -> SkyTiles {
        let columns = width.div_ceil(NOISE_TILE);
        let n = columns * height.div_ceil(NOISE_TILE);
        SkyTiles {
            columns,
            sum: vec![0.0; n],
            count: vec![0; n],
        }
    }

    /// Adds the energies of row `y` where `mask` is 1 (0 elsewhere).
    fn add_row(&mut self, y: usize, energy: &[f32], mask: &[f32]) {
        let first = (y / NOISE_TILE) * self.columns;
        for (t, (e, m)) in energy
            .chunks(NOISE_TILE)
            .zip(mask.chunks(NOISE_TILE))
            .enumerate()
        {
            let count: f32 = m.iter().sum();
            if count > 0.0 {
                let sum: f32 = e.iter().zip(m).map(|(e, m)| e * m).sum();
                self.sum[first + t] += f64::from(sum);
                self.count[first + t] += count as usize;
            }
        }
    }

    /// The robust mean tile energy; `None` with fewer than [`MIN_SKY_TILES`] usable tiles.
    fn noise_energy(&self) -> Option<SkyNoise> {
        let tiles: Vec<(usize, f64)> = (0..self.sum.len())
            .filter(|&t| self.count[t] >= MIN_TILE_PIXELS)
            .map(|t| (t, self.sum[t] / self.count[t] as f64))
            .collect();
        if tiles.len() < MIN_SKY_TILES {
            return None;
        }
        let mut means: Vec<f64> = tiles.iter().map(|t| t.1).collect();
        let median = median_of(&mut means);
        let mut deviations: Vec<f64> = means.iter().map(|m| (m - median).abs()).collect();
        let limit = median + TEXTURE_MADS * 1.4826 * median_of(&mut deviations);
        let (mut sum, mut used, mut textured) = (0.0, 0usize, 0usize);
        let mut bounds: Option<[usize; 4]> = None;
        for &(t, mean) in &tiles {
            if mean <= limit {
                sum += mean;
                used += 1;
                continue;
            }
            textured += 1;
            let (x0, y0) = (
                (t % self.columns) * NOISE_TILE,
                (t / self.columns) * NOISE_TILE,
            );
            let tile = [x0, y0, x0 + NOISE_TILE, y0 + NOISE_TILE];
            bounds = Some(bounds.map_or(tile, |b| {
                [
                    b[0].min(tile[0]),
                    b[1].min(tile[1]),
                    b[2].max(tile[2]),
                    b[3].max(tile[3]),
                ]
            }));
        }
        Some(SkyNoise {
            energy: sum / used as f64,
            used,
            tiles: tiles.len(),
            textured: (textured, bounds),
        })
    }
}

fn median_of(values: &mut [f64]) -> f64 {
    let mid = values.len() / 2;
    values.select_nth_unstable_by(mid, f64::total_cmp);
    values[mid]
}

/// The descriptor of `image` (grey levels, row-major, the weights' size): m and its noise
/// floor f as the module documentation defines them.
pub fn descriptor(image: &[f32], weights: &Weights) -> Result<Descriptor, ContrastError> {
    let (width, height) = (weights.width, weights.height);
    if image.len() != width * height || width < 3 || height < 3 {
        return Err(ContrastError::SizeMismatch {
            pixels: image.len(),
            weights: weights.weight.len(),
            sky: weights.sky.len(),
        });
    }
    let saturation = match weights.saturation {
        Saturation::Detect => detect_saturation(image),
        Saturation::Level(level) => Some(level),
    };
    let a_inf = sky_intensity(image, &weights.sky_samples, saturation).unwrap_or(0.0);
    if a_inf.is_nan() || a_inf <= 0.0 {
        return Err(ContrastError::NoSky(a_inf));
    }
    let clipped = saturation.map(|level| near_saturated(image, width, height, level));
    let (mut num, mut den, mut level, mut dropped) = (0.0f64, 0.0f64, 0.0f64, 0usize);
    let mut tiles = SkyTiles::new(width, height);
    let (mut energy, mut weight, mut sky) = (
        vec![0.0f32; width],
        vec![0.0f32; width],
        vec![0.0f32; width],
    );
    for y in 1..height - 1 {
        let (weighted, has_sky) = weights.active_rows[y];
        if !(weighted || has_sky) {
            continue;
        }
        let at = y * width..(y + 1) * width;
        row_energy(
            &image[at.start - width..at.start],
            &image[at.clone()],
            &image[at.end..at.end + width],
            &mut energy,
        );
        let (row_weight, row_sky) = match &clipped {
            None => (
                &weights.weight[at.clone()],
                &weights.sky_interior[at.clone()],
            ),
            Some(clipped) => {
                weight.copy_from_slice(&weights.weight[at.clone()]);
                sky.copy_from_slice(&weights.sky_interior[at.clone()]);
                for ((w, s), &c) in weight.iter_mut().zip(&mut sky).zip(&clipped[at.clone()]) {
                    if c {
                        dropped += (*w > 0.0) as usize;
                        *w = 0.0;
                        *s = 0.0;
                    }
                }
                (&weight[..], &sky[..])
            }
        };
        if weighted {
            let [n, d, l] = weighted_sums(row_weight, &energy, &image[at]);
            num += n;
            den += d;
            level += l;
        }
        if has_sky {
            tiles.add_row(y, &energy, row_sky);
        }
    }
    if den <= 0.0 {
        return Err(if dropped > 0 {
            ContrastError::AllSaturated(dropped)
        } else {
            ContrastError::NoWeight
        });
    }
    let (noise_energy, noise, textured_sky) = match tiles.noise_energy() {
        Some(sky) => (
            sky.energy,
            NoiseSource::Sky {
                used: sky.used,
                tiles: sky.tiles,
            },
            sky.textured,
        ),
        None => {
            let sigma = noise_sigma(image, width, height);
            (
                NOISE_ENERGY_PER_VARIANCE * sigma * sigma,
                NoiseSource::WhiteNoise { sigma },
                (0, None),
            )
        }
    };
    Ok(Descriptor {
        m: (num / den).sqrt() / a_inf,
        noise_floor: noise_energy.sqrt() / a_inf,
        sky_intensity: a_inf,
        scene_intensity: level / den,
        noise,
        textured_sky,
        saturation_level: saturation,
        saturated_pixels: dropped,
    })
}

/// What a series' descriptors say about its sky and its exposure, for the warnings a user
/// must see: a "sky" that is textured or darker than the scene is not the horizon sky eq. 4
/// needs (a mountain beyond the 3D model, a wall, clouds), and saturation or the white-noise
/// fallback change what the descriptor measures.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SeriesCheck {
    /// Images checked.
    pub images: usize,
    /// Images with more than [`TEXTURED_SKY_FRACTION`] of their sky tiles textured.
    pub textured_sky_images: usize,
    /// The box `[x0, y0, x1, y1)` holding their textured tiles.
    pub textured_box: Option<[usize; 4]>,
    /// Images whose sky intensity A∞ is below the mean of the measured scene pixels.
    pub dark_sky_images: usize,
    /// Images whose noise fell back to Immerkær's white-noise σ.
    pub white_noise_images: usize,
    /// Images with a saturation level.
    pub saturated_images: usize,
}

/// An image's sky is textured when more than this fraction of its sky tiles are.
pub const TEXTURED_SKY_FRACTION: f64 = 0.2;

impl SeriesCheck {
    /// Counts one image's descriptor.
    pub fn add(&mut self, d: &Descriptor) {
        self.images += 1;
        let (textured, bounds) = d.textured_sky;
        let tiles = match d.noise {
            NoiseSource::Sky { tiles, .. } => tiles,
            NoiseSource::WhiteNoise { .. } => {
                self.white_noise_images += 1;
                0
            }
        };
        if tiles > 0 && textured as f64 > TEXTURED_SKY_FRACTION * tiles as f64 {
            self.textured_sky_images += 1;
            if let Some(b) = bounds {
                self.textured_box = Some(self.textured_box.map_or(b, |a| {
                    [
                        a[0].min(b[0]),
                        a[1].min(b[1]),
                        a[2].max(b[2]),
                        a[3].max(b[3]),
                    ]
                }));
            }
        }
        if d.sky_intensity < d.scene_intensity {
            self.dark_sky_images += 1;
        }
        if d.saturation_level.is_some() {
            self.saturated_images += 1;
        }
    }

    /// The warnings the counts call for (empty when all is well): a textured or dark sky in
    /// more than a quarter of the images, and any white-noise fallback.
    pub fn warnings(&self) -> Vec<String> {
        let mut w = Vec::new();
        let many = |n: usize| 4 * n > self.images;
        if many(self.textured_sky_images) {
            let region = self.textured_box.map_or(String::new(), |[x0, y0, x1, y1]| {
                format!(" in the region x {x0}–{x1}, y {y0}–{y1} (pixels)")
            });
            w.push(format!(
                "the sky is textured{region} in {} of {} images: a surface beyond the 3D model                  (a mountain?) or clouds taken for sky; those tiles are left out of the noise,                  but A∞ may be wrong — check sky.png, or give --sky-region on clear sky",
                self.textured_sky_images, self.images
            ));
        }
        if many(self.dark_sky_images) {
            w.push(format!(
                "the sky is darker than the scene in {} of {} images: it is not the horizon sky                  eq. 4 needs (a surface beyond the 3D model, or a wrong sky mask) — check                  sky.png, or give --sky-region on clear sky",
                self.dark_sky_images, self.images
            ));
        }
        if self.white_noise_images > 0 {
            w.push(format!(
                "{} of {} images have too little sky to measure the noise on ({MIN_SKY_TILES}                  tiles of {NOISE_TILE}² pixels needed): their noise floor assumes white noise,                  which JPEG compression breaks",
                self.white_noise_images, self.images
            ));
        }
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    fn noisy(
        w: usize,
        h: usize,
        sigma: f64,
        base: impl Fn(usize, usize) -> f64,
        seed: u64,
    ) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = Normal::new(0.0, sigma).unwrap();
        // Grey levels as fractions of an 8-bit full scale, as `measure` reads images.
        (0..w * h)
            .map(|i| ((base(i % w, i / w) + n.sample(&mut rng)) / 255.0) as f32)
            .collect()
    }

    /// A camera with the sky on the rows above `horizon` and every pixel below it weighted.
    fn half_sky(w: usize, h: usize, horizon: usize) -> Weights {
        let sky: Vec<bool> = (0..w * h).map(|i| i / w < horizon).collect();
        let ones = vec![1.0f32; w * h];
        let range = vec![100.0f32; w * h];
        Weights::new(w, h, &ones, &range, &sky, 0.5).unwrap()
    }

    #[test]
    fn a_ramp_has_its_slope_squared_as_energy() {
        let (w, h) = (20, 10);
        let img: Vec<f32> = (0..w * h).map(|i| 3.0 * (i % w) as f32).collect();
        let g = gradient_energy(&img, w, h);
        assert!((g[5 * w + 7] - 9.0).abs() < 1e-5);
        assert_eq!(g[0], 0.0);
    }

    #[test]
    fn noise_sigma_is_recovered_on_flat_and_textured_images() {
        for sigma in [0.5, 2.0, 8.0] {
            let flat = noisy(300, 200, sigma, |_, _| 100.0, 1);
            let s = 255.0 * noise_sigma(&flat, 300, 200);
            assert!((s / sigma - 1.0).abs() < 0.03, "σ {sigma}: {s}");
            let textured = noisy(
                300,
                200,
                sigma,
                |x, y| {
                    80.0 + 0.2 * x as f64
                        + if (x / 50 + y / 50) % 2 == 0 {
                            40.0
                        } else {
                            0.0
                        }
                },
                2,
            );
            let s = 255.0 * noise_sigma(&textured, 300, 200);
            assert!((s / sigma - 1.0).abs() < 0.08, "σ {sigma} textured: {s}");
        }
    }

    /// A band-limited texture: a fixed sum of sinusoids of 4 to 40 pixel wavelengths.
    fn uniform_texture(x: usize, y: usize) -> f64 {
        (0..12)
            .map(|k| {
                let k = k as f64;
                let (wavelength, angle, phase) = (4.0 + 3.0 * k, 0.7 * k, 1.3 * k);
                let u = x as f64 * f64::cos(angle) + y as f64 * f64::sin(angle);
                (std::f64::consts::TAU * u / wavelength + phase).sin()
            })
            .sum::<f64>()
    }

    /// Sparse edges: a square wave of 64-pixel period (a vertical step every 32 pixels).
    fn sparse_edges(x: usize, _y: usize) -> f64 {
        if (x / 32) % 2 == 0 {
            1.0
        } else {
            0.0
        }
    }

    /// Issue 14: m_s = √(m² − f²) is unbiased to 2 % from signal/noise 0.25 to 100, for a
    /// uniform texture and for sparse edges (Monte Carlo over seeds).
    #[test]
    fn issue_14_scene_contrast_is_unbiased_from_snr_a_quarter_to_a_hundred() {
        // At S/N 0.25 one image's m_s scatters by ~10 % (less on larger images), so the test
        // images are large and the seeds many enough for a standard error of the mean < 0.6 %.
        let (w, h, horizon, amplitude, sky_level) = (640, 480, 240, 0.5, 150.0);
        let weights = half_sky(w, h, horizon);
        type Texture = fn(usize, usize) -> f64;
        let textures: [(&str, Texture); 2] = [
            ("uniform texture", uniform_texture),
            ("sparse edges", sparse_edges),
        ];
        for (name, texture) in textures {
            let base = |x: usize, y: usize| {
                if y < horizon {
                    sky_level
                } else {
                    100.0 + amplitude * texture(x, y)
                }
            };
            let clean: Vec<f32> = (0..w * h)
                .map(|i| (base(i % w, i / w) / 255.0) as f32)
                .collect();
            let truth = descriptor(&clean, &weights).unwrap().m;
            for snr in [0.25, 0.5, 1.0, 2.0, 10.0, 100.0] {
                // The noise σ (grey levels) whose floor √0.375 σ / A∞ is truth / snr.
                let sigma = truth * sky_level / (snr * NOISE_ENERGY_PER_VARIANCE.sqrt());
                let seeds = ((250.0 * (0.25 / snr).powi(4)).ceil() as u64).max(4);
                let mut sum = 0.0;
                for seed in 0..seeds {
                    let image = noisy(w, h, sigma, base, seed);
                    let d = descriptor(&image, &weights).unwrap();
                    assert!(
                        matches!(d.noise, NoiseSource::Sky { .. }),
                        "{name} {snr}: {d:?}"
                    );
                    sum += d.scene_contrast();
                }
                let bias = sum / seeds as f64 / truth - 1.0;
                assert!(bias.abs() < 0.02, "{name}, S/N {snr}: bias {bias:+.4}");
            }
        }
    }

    #[test]
    fn issue_14_jpeg_noise_is_measured_on_the_sky_where_immerkaer_fails() {
        use image::codecs::jpeg::JpegEncoder;
        let (w, h, horizon) = (320, 240, 120);
        let weights = half_sky(w, h, horizon);
        let base = |x: usize, y: usize| {
            if y < horizon {
                200.0
            } else {
                120.0 + 1.5 * uniform_texture(x, y)
            }
        };
        let clean: Vec<f32> = (0..w * h)
            .map(|i| (base(i % w, i / w) / 255.0) as f32)
            .collect();
        let truth = descriptor(&clean, &weights).unwrap().m;
        let image = noisy(w, h, 3.0, base, 9);
        let bytes: Vec<u8> = image
            .iter()
            .map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8)
            .collect();
        let mut jpeg = Vec::new();
        JpegEncoder::new_with_quality(&mut jpeg, 85)
            .encode(&bytes, w as u32, h as u32, image::ExtendedColorType::L8)
            .unwrap();
        let decoded = image::load_from_memory(&jpeg).unwrap().to_luma8();
        let levels: Vec<f32> = decoded
            .as_raw()
            .iter()
            .map(|&v| f32::from(v) / 255.0)
            .collect();
        let d = descriptor(&levels, &weights).unwrap();
        let on_sky = d.scene_contrast();
        // The same image with white noise of Immerkær's σ as the floor: JPEG took out the
        // high frequencies Immerkær's mask sees, so it leaves noise in the contrast.
        let sigma = noise_sigma(&levels, w, h);
        let white = (d.m.powi(2)
            - NOISE_ENERGY_PER_VARIANCE * sigma * sigma / d.sky_intensity.powi(2))
        .max(0.0)
        .sqrt();
        assert!(
            (on_sky / truth - 1.0).abs() < 0.1,
            "sky-measured: {on_sky} vs {truth}"
        );
        assert!(
            white / truth - 1.0 > 0.15,
            "white-noise floor: {white} vs {truth}"
        );
    }

    #[test]
    fn issue_14_saturation_is_detected_and_kept_out() {
        let (w, h, horizon) = (200, 120, 40);
        let weights = half_sky(w, h, horizon);
        // A video-range camera: the sky clips at 235, and so does a highlight in the scene.
        let clipped_at = |clip: f64, seed: u64| -> Vec<f32> {
            noisy(
                w,
                h,
                1.0,
                |x, y| {
                    if y < horizon || (60..80).contains(&x) {
                        260.0
                    } else {
                        100.0 + 5.0 * sparse_edges(x, y)
                    }
                },
                seed,
            )
            .iter()
            .map(|v| v.min((clip / 255.0) as f32))
            .collect()
        };
        let video = clipped_at(235.0, 4);
        let spike = top_spike(&video).expect("a spike at 235");
        assert!((spike * 255.0 - 234.5).abs() < 1e-3);
        // Below full scale one image is not enough; a series at the same level is.
        assert_eq!(detect_saturation(&video), None);
        let spikes: Vec<Option<f32>> = (0..8).map(|s| top_spike(&clipped_at(235.0, s))).collect();
        let level = series_saturation(&spikes).expect("the series clips at 235");
        let moving: Vec<Option<f32>> = (0..8)
            .map(|s| top_spike(&clipped_at(200.0 + 5.0 * s as f64, s)))
            .collect();
        assert_eq!(series_saturation(&moving), None);
        let d = descriptor(
            &video,
            &weights.clone().with_saturation(Saturation::Level(level)),
        )
        .unwrap();
        assert_eq!(d.saturation_level, Some(level));
        // The clipped columns and their neighbours are out of the descriptor: 22 columns of
        // the 78 weighted rows; A∞ and the noise come from the unclipped sky only — none here,
        // so A∞ falls back to the clipped sky and the noise to Immerkær's σ.
        assert_eq!(d.saturated_pixels, 22 * (h - horizon - 2));
        assert!(matches!(d.noise, NoiseSource::WhiteNoise { .. }));
        // A full-scale spike is saturation on its own.
        assert!(detect_saturation(&clipped_at(255.0, 4)).is_some());
        // A natural image has no spike at its top.
        let natural = noisy(w, h, 8.0, |_, _| 120.0, 5);
        assert_eq!(top_spike(&natural), None);
        // A set level applies whatever the histogram.
        let set = weights.with_saturation(Saturation::Level(0.3));
        let d = descriptor(&natural, &set);
        assert!(matches!(d, Err(ContrastError::AllSaturated(_))), "{d:?}");
    }

    #[test]
    fn issue_14_textured_sky_is_named_and_left_out_of_the_noise() {
        let (w, h, horizon) = (320, 240, 120);
        let weights = half_sky(w, h, horizon);
        let flat = noisy(w, h, 2.0, |_, y| if y < horizon { 200.0 } else { 100.0 }, 6);
        let reference = descriptor(&flat, &weights).unwrap();
        assert_eq!(reference.textured_sky.0, 0);
        // A mountain beyond the model in the sky's lower left corner.
        let mountain = noisy(
            w,
            h,
            2.0,
            |x, y| {
                if y < horizon && x < 64 && y >= 64 {
                    150.0 + 20.0 * sparse_edges(4 * x, y)
                } else if y < horizon {
                    200.0
                } else {
                    100.0
                }
            },
            6,
        );
        let d = descriptor(&mountain, &weights).unwrap();
        let (count, bounds) = d.textured_sky;
        assert!(count >= 8, "{count} textured tiles");
        let [x0, y0, x1, y1] = bounds.unwrap();
        assert!(
            x0 == 0 && y0 >= 48 && x1 <= 80 && y1 <= horizon + NOISE_TILE,
            "{bounds:?}"
        );
        assert!((d.noise_floor / reference.noise_floor - 1.0).abs() < 0.05);
    }

    #[test]
    fn without_sky_the_noise_is_white_noise_of_immerkaers_sigma() {
        let (w, h) = (64, 48);
        let image = noisy(w, h, 2.0, |_, y| if y < 2 { 200.0 } else { 100.0 }, 7);
        let weights = half_sky(w, h, 2);
        let d = descriptor(&image, &weights).unwrap();
        let NoiseSource::WhiteNoise { sigma } = d.noise else {
            panic!("{:?}", d.noise)
        };
        assert!(
            (d.noise_floor - NOISE_ENERGY_PER_VARIANCE.sqrt() * sigma / d.sky_intensity).abs()
                < 1e-12
        );
    }

    #[test]
    fn gain_cancels_and_weights_select_pixels() {
        let (w, h) = (64, 48);
        let img: Vec<f32> = (0..w * h)
            .map(|i| {
                if i / w < 10 {
                    100.0 / 255.0
                } else {
                    (20.0 + 2.0 * (i % w) as f32) / 255.0
                }
            })
            .collect();
        let sky: Vec<bool> = (0..w * h).map(|i| i / w < 10).collect();
        let ones = vec![1.0f32; w * h];
        let range = vec![50.0f32; w * h];
        let weights = Weights::new(w, h, &ones, &range, &sky, 0.5).unwrap();
        // Not on the border, not next to the sky.
        assert_eq!(weights.weight[11 * w + 5], 1.0);
        assert_eq!(weights.weight[10 * w + 5], 0.0);
        assert_eq!(weights.weight[20 * w], 0.0);
        let a = descriptor(&img, &weights).unwrap();
        // A ramp of 2 grey levels per pixel under a sky of 100.
        assert!((a.m - 0.02).abs() < 1e-9, "{}", a.m);
        let brighter: Vec<f32> = img.iter().map(|p| 1.5 * p).collect();
        let b = descriptor(&brighter, &weights).unwrap();
        assert!((a.m / b.m - 1.0).abs() < 1e-6);
        let none = vec![-0.5f32; w * h];
        assert_eq!(
            Weights::new(w, h, &none, &range, &sky, 0.0),
            Err(ContrastError::NoWeight)
        );
        let no_depth = vec![f32::NAN; w * h];
        assert_eq!(
            Weights::new(w, h, &ones, &no_depth, &sky, 0.0),
            Err(ContrastError::NoWeight)
        );
        let dark = vec![0.0f32; w * h];
        assert!(matches!(
            descriptor(&dark, &weights),
            Err(ContrastError::NoSky(_))
        ));
    }

    #[test]
    fn issue_14_a_textured_or_dark_sky_is_warned_about() {
        let (w, h, horizon) = (320, 240, 120);
        let weights = half_sky(w, h, horizon);
        let mountain = noisy(
            w,
            h,
            2.0,
            |x, y| {
                if y < horizon && y >= 80 {
                    60.0 + 30.0 * sparse_edges(4 * x, y)
                } else if y < horizon {
                    80.0
                } else {
                    100.0
                }
            },
            8,
        );
        let d = descriptor(&mountain, &weights).unwrap();
        let mut check = SeriesCheck::default();
        for _ in 0..3 {
            check.add(&d);
        }
        let warnings = check.warnings();
        assert_eq!(warnings.len(), 2, "{warnings:?}");
        assert!(
            warnings[0].contains("textured in the region x 0–320, y 80–128"),
            "{warnings:?}"
        );
        assert!(warnings[1].contains("darker than the scene in 3 of 3"));
        let clean = noisy(w, h, 2.0, |_, y| if y < horizon { 200.0 } else { 100.0 }, 8);
        let mut check = SeriesCheck::default();
        check.add(&descriptor(&clean, &weights).unwrap());
        assert!(check.warnings().is_empty());
    }
}
