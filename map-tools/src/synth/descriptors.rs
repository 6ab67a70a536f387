//! The generated worlds' local descriptors: a persistent 128-d descriptor per appearance key,
//! and the noise a condition adds to each observation of it.
//!
//! Two models ([`DescriptorModel`]), both stored as COLMAP stores SIFT (non-negative,
//! L2 norm 512, clamped to 255, uint8):
//! - `isotropic` (the default): independent heavy-tailed dimensions plus independent
//!   noise. No subspace holds the signal: 64 principal components keep about 54 % of the
//!   variance.
//! - `sift-like`: the second-order statistics of real SIFT. Real descriptors are strongly
//!   correlated (neighbouring gradient-histogram bins): on the lund photos' COLMAP SIFT
//!   (`../shared/data/lund/database.db`, 182,348 descriptors) the principal components'
//!   standard deviations fall as about `1122 (i + 9.46)^-1.06` for component `i` from 1,
//!   and 16 / 32 / 64 components keep 68.7 / 84.0 / 94.7 % of the variance. This model
//!   draws a descriptor as `mean + Q (s * z)`, with `s` that curve, `z` standard normal and
//!   `Q` a fixed orthonormal basis (a Walsh-Hadamard transform after fixed random signs),
//!   clipped at 0 and normalised; the noise is drawn the same way, with the same total
//!   energy as the isotropic model's, so it too lies mostly in the leading components. Its
//!   database descriptors keep about 65 / 82 / 93 % (`pack --descriptors pca64` prints the
//!   64-component figure).

use std::sync::OnceLock;

use semloc::rng::SplitMix64;

use super::world::mix;

/// Descriptor dimension (SIFT).
pub const DESCRIPTOR_DIM: usize = 128;

/// How the generated descriptors are distributed (`synth --descriptor-model`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum DescriptorModel {
    /// Independent dimensions and independent noise.
    #[default]
    Isotropic,
    /// Real SIFT's principal-component spectrum, for signal and noise.
    SiftLike,
}

impl DescriptorModel {
    /// The model's name as the `--descriptor-model` flag spells it.
    pub fn name(self) -> &'static str {
        match self {
            DescriptorModel::Isotropic => "isotropic",
            DescriptorModel::SiftLike => "sift-like",
        }
    }
}

/// SIFT's per-dimension mean in uint8 units, about the lund photos' 35.6.
const SIFT_MEAN: f32 = 35.0;

/// The persistent descriptor of appearance `key`, before rounding: non-negative, L2 norm
/// 512 (before the clamp to 255), as COLMAP's SIFT stores it.
pub fn base_descriptor(model: DescriptorModel, key: u64) -> [f32; DESCRIPTOR_DIM] {
    let mut v = match model {
        DescriptorModel::Isotropic => heavy_tailed(key),
        DescriptorModel::SiftLike => {
            let mut rng = SplitMix64::new(mix(key, 0x51F7));
            let mut v = correlated(&mut rng, 1.0);
            for x in &mut v {
                *x = (*x + SIFT_MEAN).max(0.0);
            }
            v
        }
    };
    let norm = v.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-12);
    for x in &mut v {
        *x = (*x / norm * 512.0).min(255.0);
    }
    v
}

/// Adds `sigma`-sized noise (per dimension, in uint8 units; for `sift-like` the same total
/// energy, `sigma^2 * 128`, along the spectrum) to `base` and rounds it into `out`.
pub fn add_noise(
    model: DescriptorModel,
    base: &[f32; DESCRIPTOR_DIM],
    sigma: f32,
    rng: &mut SplitMix64,
    out: &mut [u8],
) {
    match model {
        DescriptorModel::Isotropic => {
            for (o, b) in out.iter_mut().zip(base) {
                *o = (b + sigma * fast_normal(rng)).round().clamp(0.0, 255.0) as u8;
            }
        }
        DescriptorModel::SiftLike => {
            let noise = correlated(rng, sigma * (DESCRIPTOR_DIM as f32).sqrt() / spectrum().norm);
            for ((o, b), n) in out.iter_mut().zip(base).zip(noise) {
                *o = (b + n).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
}

/// Random non-negative heavy-tailed dimensions (`u^3`, like gradient histograms).
fn heavy_tailed(key: u64) -> [f32; DESCRIPTOR_DIM] {
    let mut rng = SplitMix64::new(mix(key, 0xDE5C));
    let mut v = [0f32; DESCRIPTOR_DIM];
    for chunk in v.chunks_mut(4) {
        let bits = rng.next_u64();
        for (k, x) in chunk.iter_mut().enumerate() {
            let u = ((bits >> (16 * k)) & 0xFFFF) as f32 / 65535.0;
            *x = u * u * u;
        }
    }
    v
}

/// The `sift-like` model's constants, computed once per process (a city world draws tens
/// of millions of descriptors and noise vectors).
struct Spectrum {
    /// Per principal component (from 0), its standard deviation in uint8 units: the curve
    /// fitted to the lund SIFT spectrum (module docs).
    sigma: [f32; DESCRIPTOR_DIM],
    /// The basis' fixed random signs, +-1 per component: `Q = H diag(sign)`, with `H` the
    /// orthonormal Walsh-Hadamard matrix, spreads each component over every dimension.
    sign: [f32; DESCRIPTOR_DIM],
    /// `sqrt(sum of sigma^2)`: the spectrum's total standard deviation.
    norm: f32,
}

fn spectrum() -> &'static Spectrum {
    static SPECTRUM: OnceLock<Spectrum> = OnceLock::new();
    SPECTRUM.get_or_init(|| {
        let mut rng = SplitMix64::new(0x5EED_51F7_BA51_5000);
        let bits = u128::from(rng.next_u64()) | u128::from(rng.next_u64()) << 64;
        let sigma: [f32; DESCRIPTOR_DIM] = std::array::from_fn(|i| 1122.0 * (i as f32 + 10.46).powf(-1.06));
        Spectrum {
            sigma,
            sign: std::array::from_fn(|i| if bits >> i & 1 == 1 { -1.0 } else { 1.0 }),
            norm: sigma.iter().map(|s| s * s).sum::<f32>().sqrt(),
        }
    })
}

/// `Q (scale * sigma * z)`: a zero-mean vector with the spectrum's covariance times
/// `scale^2`, `z` drawn from `rng`.
fn correlated(rng: &mut SplitMix64, scale: f32) -> [f32; DESCRIPTOR_DIM] {
    let Spectrum { sigma, sign, .. } = spectrum();
    let mut v = [0f32; DESCRIPTOR_DIM];
    for (i, x) in v.iter_mut().enumerate() {
        *x = sign[i] * scale * sigma[i] * fast_normal(rng);
    }
    walsh_hadamard(&mut v);
    v
}

/// The orthonormal fast Walsh-Hadamard transform, in place.
fn walsh_hadamard(v: &mut [f32; DESCRIPTOR_DIM]) {
    let mut h = 1;
    while h < DESCRIPTOR_DIM {
        for start in (0..DESCRIPTOR_DIM).step_by(2 * h) {
            for i in start..start + h {
                let (a, b) = (v[i], v[i + h]);
                v[i] = a + b;
                v[i + h] = a - b;
            }
        }
        h *= 2;
    }
    let norm = (DESCRIPTOR_DIM as f32).sqrt().recip();
    for x in v.iter_mut() {
        *x *= norm;
    }
}

/// Approximately standard normal from one 64-bit draw (Irwin-Hall of four 16-bit
/// uniforms; cheap enough for per-dimension descriptor noise).
#[inline]
fn fast_normal(rng: &mut SplitMix64) -> f32 {
    let b = rng.next_u64();
    let s = (b & 0xFFFF) + ((b >> 16) & 0xFFFF) + ((b >> 32) & 0xFFFF) + (b >> 48);
    // Sum of 4 U(0,1) has mean 2 and variance 1/3.
    (s as f32 / 65535.0 - 2.0) * 1.732_050_8
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pack::pca::Pca;

    /// The share of the variance that the leading `k` principal components of `rows` hold
    /// (`pack`'s own PCA, as `pack --descriptors` reports it).
    fn variance_kept(rows: &[[u8; DESCRIPTOR_DIM]], ks: &[usize]) -> Vec<f64> {
        let flat: Vec<f32> = rows.iter().flatten().map(|&x| f32::from(x)).collect();
        ks.iter().map(|&k| Pca::fit(&flat, DESCRIPTOR_DIM, k).unwrap().explained_fraction()).collect()
    }

    fn observations(model: DescriptorModel, sigma: f32) -> Vec<[u8; DESCRIPTOR_DIM]> {
        let mut rng = SplitMix64::new(7);
        (0..3000u64)
            .map(|key| {
                let mut out = [0u8; DESCRIPTOR_DIM];
                add_noise(model, &base_descriptor(model, key), sigma, &mut rng, &mut out);
                out
            })
            .collect()
    }

    #[test]
    fn walsh_hadamard_is_orthonormal() {
        let mut v = [0f32; DESCRIPTOR_DIM];
        v[3] = 2.0;
        v[77] = -1.0;
        walsh_hadamard(&mut v);
        let norm2: f32 = v.iter().map(|x| x * x).sum();
        assert!((norm2 - 5.0).abs() < 1e-4, "{norm2}");
        walsh_hadamard(&mut v);
        assert!((v[3] - 2.0).abs() < 1e-5 && (v[77] + 1.0).abs() < 1e-5 && v[0].abs() < 1e-5);
    }

    #[test]
    fn sift_like_descriptors_concentrate_their_variance_as_real_sift_does() {
        // Real SIFT (lund): 84.0 % in 32 components, 94.7 % in 64.
        let kept = variance_kept(&observations(DescriptorModel::SiftLike, 4.0), &[32, 64]);
        assert!(kept[0] > 0.78 && kept[0] < 0.90, "32 components keep {:.3}", kept[0]);
        assert!(kept[1] > 0.90 && kept[1] < 0.98, "64 components keep {:.3}", kept[1]);
        let iso = variance_kept(&observations(DescriptorModel::Isotropic, 4.0), &[64]);
        assert!(iso[0] < 0.65, "isotropic: 64 components keep {:.3}", iso[0]);
    }

    #[test]
    fn both_models_store_sift_as_colmap_does() {
        for model in [DescriptorModel::Isotropic, DescriptorModel::SiftLike] {
            for key in 0..200 {
                let b = base_descriptor(model, key);
                assert!(b.iter().all(|x| (0.0..=255.0).contains(x)), "{model:?}");
                let norm = b.iter().map(|x| x * x).sum::<f32>().sqrt();
                // The clamp to 255 can only shorten the vector.
                assert!(norm <= 512.01 && norm > 400.0, "{model:?} key {key}: norm {norm}");
                assert_eq!(b, base_descriptor(model, key), "deterministic per key");
            }
        }
    }

    #[test]
    fn sift_like_noise_has_the_isotropic_noise_energy() {
        let base = base_descriptor(DescriptorModel::SiftLike, 1);
        let mut energy = [0f64; 2];
        for (m, model) in [DescriptorModel::Isotropic, DescriptorModel::SiftLike].into_iter().enumerate() {
            let mut rng = SplitMix64::new(3);
            for _ in 0..2000 {
                let mut out = [0u8; DESCRIPTOR_DIM];
                add_noise(model, &base, 10.0, &mut rng, &mut out);
                energy[m] += out.iter().zip(&base).map(|(&o, b)| (f64::from(o) - f64::from(*b)).powi(2)).sum::<f64>();
            }
        }
        let ratio = energy[1] / energy[0];
        assert!((0.85..1.15).contains(&ratio), "sift-like / isotropic noise energy {ratio:.3}");
    }
}
