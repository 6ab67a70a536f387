//! Peak-rate probes: how many multiply-adds per second this core can do with the
//! instruction each matching kernel is built on, measured with register-only loops.
//! `map-tools bench` reports the matcher's throughput against these limits. They are
//! benchmark instruments, not kernels: compiled only with the `tools` feature, never into
//! the vehicle build.
//!
//! `unsafe`: each probe is an `asm!` loop touching registers only (no memory, no stack),
//! run only after [`Kernel::resolve`] confirmed the CPU has its instruction set.

use super::simd::Kernel;
use crate::matching::DescriptorKind;

/// Multiply-adds per second of a register-only loop of the instruction the integer matcher
/// of `kernel` uses, on the calling thread: `vpdpbusd zmm` (64 per instruction) for
/// AVX-512 VNNI, `vpmaddwd ymm` + `vpaddd ymm` (16 per pair) for AVX2, `udot v.4s` (16 per
/// instruction) for NEON dot product, `umull` + `uadalp` (8 per pair) for NEON, and a scalar
/// i32 multiply-add chain for `Scalar` (nominal only); `tdpbusd` (16,384 per instruction) for
/// AMX. Takes about 0.1 s.
pub fn peak_madd_rate(kernel: Kernel) -> f64 {
    let kernel = kernel.resolve();
    measure_rate(|iterations| match kernel {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the kernel is supported (resolved above).
        Kernel::Avx512Vnni => unsafe { x86::peak_vpdpbusd(iterations) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the kernel is supported (resolved above): the process has the tile state.
        Kernel::Amx => unsafe { super::simd::peak_tdpbusd(iterations) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the kernel is supported (resolved above).
        Kernel::Avx2 => unsafe { x86::peak_vpmaddwd(iterations) },
        #[cfg(all(target_arch = "aarch64", target_endian = "little"))]
        // SAFETY: the kernel is supported (resolved above).
        Kernel::NeonDotprod => unsafe { aarch64::peak_udot(iterations) },
        #[cfg(all(target_arch = "aarch64", target_endian = "little"))]
        // SAFETY: the kernel is supported (resolved above).
        Kernel::Neon => unsafe { aarch64::peak_umull_uadalp(iterations) },
        _ => peak_scalar(iterations),
    })
}

/// One kernel's peak rates, each probe run once, and which of them bounds the matcher of
/// each descriptor kind ([`PeakRates::matching`]). Per second, on the calling thread.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PeakRates {
    /// Integer multiply-adds: [`peak_madd_rate`].
    pub madd: f64,
    /// f32 FMAs: [`peak_fma_rate`].
    pub fma: f64,
    /// Multiply-adds of the instruction that multiplies I4 and I2 codes as codes, where the
    /// kernel does ([`DescriptorKind::matched_as_codes`]): `vpmaddubsw ymm` + `vpaddw ymm`
    /// (32 per pair) on AVX2. `None` where the codes are spread to int8 and `madd` bounds them.
    pub codes: Option<f64>,
}

impl PeakRates {
    /// Runs the probes of `kernel` (resolved first): about 0.1 s each, two or three.
    pub fn measure(kernel: Kernel) -> Self {
        let kernel = kernel.resolve();
        Self {
            madd: peak_madd_rate(kernel),
            fma: peak_fma_rate(kernel),
            codes: DescriptorKind::I4.matched_as_codes(kernel).then(|| peak_code_madd_rate(kernel)),
        }
    }

    /// The rate of the instruction that matches descriptors of `kind`: `fma` for F16 (widened
    /// to f32), `codes` for I4 and I2 where the kernel multiplies codes, `madd` otherwise.
    pub fn matching(&self, kind: DescriptorKind) -> f64 {
        match (kind, self.codes) {
            (DescriptorKind::F16, _) => self.fma,
            (kind, Some(codes)) if kind.is_packed() => codes,
            _ => self.madd,
        }
    }
}

/// [`PeakRates::codes`]: `vpmaddubsw ymm` + `vpaddw ymm` on AVX2; [`peak_madd_rate`] on every
/// kernel that spreads codes to int8.
fn peak_code_madd_rate(kernel: Kernel) -> f64 {
    match kernel {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: AVX2 is supported (the kernel was resolved by `PeakRates::measure`).
        Kernel::Avx2 => measure_rate(|n| unsafe { x86::peak_vpmaddubsw(n) }),
        _ => peak_madd_rate(kernel),
    }
}

/// Multiply-adds per second of a register-only loop of the f32 FMA the float matcher and
/// retrieval of `kernel` use (`vfmadd231ps zmm`/`ymm`, `fmla v.4s`; scalar `f32::mul_add`
/// chains for `Scalar`, nominal only). Takes about 0.1 s.
pub fn peak_fma_rate(kernel: Kernel) -> f64 {
    let kernel = kernel.resolve();
    measure_rate(|iterations| match kernel {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the kernel is supported (resolved above).
        Kernel::Avx512Vnni | Kernel::Amx => unsafe { x86::peak_fma512(iterations) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the kernel is supported (resolved above).
        Kernel::Avx2 => unsafe { x86::peak_fma256(iterations) },
        #[cfg(all(target_arch = "aarch64", target_endian = "little"))]
        // SAFETY: the kernel is supported (resolved above).
        Kernel::Neon | Kernel::NeonDotprod => unsafe { aarch64::peak_fmla(iterations) },
        _ => peak_scalar(iterations),
    })
}

/// Runs `run(iterations)` (which returns the multiply-adds it did) with growing counts, up
/// to runs of 20 ms, for 0.3 s in all, and returns the best rate. On a shared virtual machine
/// a 0.1 s window once caught only slowed-down runs (a peak 20 % below the same host's other
/// measurements that hour, docs/PERFORMANCE.md); the best of a longer window is the
/// machine's limit more often.
fn measure_rate(mut run: impl FnMut(u64) -> u64) -> f64 {
    let mut iterations = 1u64 << 14;
    let mut best = 0.0f64;
    let mut measured = 0.0f64;
    while measured < 0.3 {
        let start = std::time::Instant::now();
        let madds = run(iterations);
        let seconds = start.elapsed().as_secs_f64();
        measured += seconds;
        if seconds > 0.0 {
            best = best.max(madds as f64 / seconds);
        }
        if seconds < 0.02 {
            iterations *= 2;
        }
    }
    best
}

/// Eight independent wrapping i32 multiply-add chains (8 per iteration).
fn peak_scalar(iterations: u64) -> u64 {
    let mut acc = std::hint::black_box([1i32, 2, 3, 4, 5, 6, 7, 8]);
    let (a, b) = std::hint::black_box((3i32, 5i32));
    for _ in 0..iterations {
        for value in acc.iter_mut() {
            *value = value.wrapping_mul(a).wrapping_add(b);
        }
    }
    std::hint::black_box(acc);
    iterations * 8
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    //! One register-only loop per instruction; the caller checks the CPU features.

    use std::arch::asm;

    /// `iterations` x 16 independent `vpdpbusd zmm` (64 multiply-adds each), registers only.
    ///
    /// # Safety
    /// AVX-512 F + VNNI present.
    #[target_feature(enable = "avx512f,avx512vnni")]
    #[rustfmt::skip]
    pub(super) unsafe fn peak_vpdpbusd(iterations: u64) -> u64 {
        // SAFETY: register-only loop (no memory, no stack); the CPU has AVX-512 VNNI.
        unsafe {
            asm!(
                "vpxord zmm0, zmm0, zmm0", "vpxord zmm1, zmm1, zmm1", "vpxord zmm2, zmm2, zmm2", "vpxord zmm3, zmm3, zmm3", "vpxord zmm4, zmm4, zmm4", "vpxord zmm5, zmm5, zmm5", "vpxord zmm6, zmm6, zmm6", "vpxord zmm7, zmm7, zmm7", "vpxord zmm8, zmm8, zmm8", "vpxord zmm9, zmm9, zmm9", "vpxord zmm10, zmm10, zmm10", "vpxord zmm11, zmm11, zmm11", "vpxord zmm12, zmm12, zmm12", "vpxord zmm13, zmm13, zmm13", "vpxord zmm14, zmm14, zmm14", "vpxord zmm15, zmm15, zmm15",
                "vpternlogd zmm16, zmm16, zmm16, 0xff", "vpternlogd zmm17, zmm17, zmm17, 0xff",
                "2:",
                "vpdpbusd zmm0, zmm16, zmm17", "vpdpbusd zmm1, zmm16, zmm17",
                "vpdpbusd zmm2, zmm16, zmm17", "vpdpbusd zmm3, zmm16, zmm17",
                "vpdpbusd zmm4, zmm16, zmm17", "vpdpbusd zmm5, zmm16, zmm17",
                "vpdpbusd zmm6, zmm16, zmm17", "vpdpbusd zmm7, zmm16, zmm17",
                "vpdpbusd zmm8, zmm16, zmm17", "vpdpbusd zmm9, zmm16, zmm17",
                "vpdpbusd zmm10, zmm16, zmm17", "vpdpbusd zmm11, zmm16, zmm17",
                "vpdpbusd zmm12, zmm16, zmm17", "vpdpbusd zmm13, zmm16, zmm17",
                "vpdpbusd zmm14, zmm16, zmm17", "vpdpbusd zmm15, zmm16, zmm17",
                "dec {n}",
                "jnz 2b",
                n = inout(reg) iterations.max(1) => _,
                out("zmm0") _, out("zmm1") _, out("zmm2") _, out("zmm3") _,
                out("zmm4") _, out("zmm5") _, out("zmm6") _, out("zmm7") _,
                out("zmm8") _, out("zmm9") _, out("zmm10") _, out("zmm11") _,
                out("zmm12") _, out("zmm13") _, out("zmm14") _, out("zmm15") _,
                out("zmm16") _, out("zmm17") _,
                options(nomem, nostack),
            );
        }
        iterations.max(1) * 16 * 64
    }

    /// `iterations` x 8 independent `vpmaddwd ymm` + `vpaddd ymm` (16 multiply-adds per
    /// pair), registers only.
    ///
    /// # Safety
    /// AVX2 present.
    #[target_feature(enable = "avx2")]
    #[rustfmt::skip]
    pub(super) unsafe fn peak_vpmaddwd(iterations: u64) -> u64 {
        // SAFETY: register-only loop (no memory, no stack); the CPU has AVX2.
        unsafe {
            asm!(
                "vpcmpeqd ymm14, ymm14, ymm14", "vpcmpeqd ymm15, ymm15, ymm15",
                "2:",
                "vpmaddwd ymm8, ymm14, ymm15", "vpaddd ymm0, ymm0, ymm8",
                "vpmaddwd ymm9, ymm14, ymm15", "vpaddd ymm1, ymm1, ymm9",
                "vpmaddwd ymm10, ymm14, ymm15", "vpaddd ymm2, ymm2, ymm10",
                "vpmaddwd ymm11, ymm14, ymm15", "vpaddd ymm3, ymm3, ymm11",
                "vpmaddwd ymm12, ymm14, ymm15", "vpaddd ymm4, ymm4, ymm12",
                "vpmaddwd ymm13, ymm14, ymm15", "vpaddd ymm5, ymm5, ymm13",
                "vpmaddwd ymm8, ymm14, ymm15", "vpaddd ymm6, ymm6, ymm8",
                "vpmaddwd ymm9, ymm14, ymm15", "vpaddd ymm7, ymm7, ymm9",
                "dec {n}",
                "jnz 2b",
                n = inout(reg) iterations.max(1) => _,
                out("ymm0") _, out("ymm1") _, out("ymm2") _, out("ymm3") _,
                out("ymm4") _, out("ymm5") _, out("ymm6") _, out("ymm7") _,
                out("ymm8") _, out("ymm9") _, out("ymm10") _, out("ymm11") _,
                out("ymm12") _, out("ymm13") _, out("ymm14") _, out("ymm15") _,
                options(nomem, nostack),
            );
        }
        iterations.max(1) * 8 * 16
    }

    /// `iterations` x 8 independent `vpmaddubsw ymm` + `vpaddw ymm` (32 multiply-adds per
    /// pair), registers only.
    ///
    /// # Safety
    /// AVX2 present.
    #[target_feature(enable = "avx2")]
    #[rustfmt::skip]
    pub(super) unsafe fn peak_vpmaddubsw(iterations: u64) -> u64 {
        // SAFETY: register-only loop (no memory, no stack); the CPU has AVX2.
        unsafe {
            asm!(
                "vpcmpeqd ymm14, ymm14, ymm14", "vpcmpeqd ymm15, ymm15, ymm15",
                "2:",
                "vpmaddubsw ymm8, ymm14, ymm15", "vpaddw ymm0, ymm0, ymm8",
                "vpmaddubsw ymm9, ymm14, ymm15", "vpaddw ymm1, ymm1, ymm9",
                "vpmaddubsw ymm10, ymm14, ymm15", "vpaddw ymm2, ymm2, ymm10",
                "vpmaddubsw ymm11, ymm14, ymm15", "vpaddw ymm3, ymm3, ymm11",
                "vpmaddubsw ymm12, ymm14, ymm15", "vpaddw ymm4, ymm4, ymm12",
                "vpmaddubsw ymm13, ymm14, ymm15", "vpaddw ymm5, ymm5, ymm13",
                "vpmaddubsw ymm8, ymm14, ymm15", "vpaddw ymm6, ymm6, ymm8",
                "vpmaddubsw ymm9, ymm14, ymm15", "vpaddw ymm7, ymm7, ymm9",
                "dec {n}",
                "jnz 2b",
                n = inout(reg) iterations.max(1) => _,
                out("ymm0") _, out("ymm1") _, out("ymm2") _, out("ymm3") _,
                out("ymm4") _, out("ymm5") _, out("ymm6") _, out("ymm7") _,
                out("ymm8") _, out("ymm9") _, out("ymm10") _, out("ymm11") _,
                out("ymm12") _, out("ymm13") _, out("ymm14") _, out("ymm15") _,
                options(nomem, nostack),
            );
        }
        iterations.max(1) * 8 * 32
    }

    /// `iterations` x 16 independent `vfmadd231ps zmm` (16 multiply-adds each).
    ///
    /// # Safety
    /// AVX-512 F present.
    #[target_feature(enable = "avx512f")]
    #[rustfmt::skip]
    pub(super) unsafe fn peak_fma512(iterations: u64) -> u64 {
        // SAFETY: register-only loop (no memory, no stack); the CPU has AVX-512 F.
        unsafe {
            asm!(
                "vpxord zmm0, zmm0, zmm0", "vpxord zmm1, zmm1, zmm1", "vpxord zmm2, zmm2, zmm2", "vpxord zmm3, zmm3, zmm3", "vpxord zmm4, zmm4, zmm4", "vpxord zmm5, zmm5, zmm5", "vpxord zmm6, zmm6, zmm6", "vpxord zmm7, zmm7, zmm7", "vpxord zmm8, zmm8, zmm8", "vpxord zmm9, zmm9, zmm9", "vpxord zmm10, zmm10, zmm10", "vpxord zmm11, zmm11, zmm11", "vpxord zmm12, zmm12, zmm12", "vpxord zmm13, zmm13, zmm13", "vpxord zmm14, zmm14, zmm14", "vpxord zmm15, zmm15, zmm15",
                "vpxord zmm16, zmm16, zmm16",
                "vpxord zmm17, zmm17, zmm17",
                "2:",
                "vfmadd231ps zmm0, zmm16, zmm17", "vfmadd231ps zmm1, zmm16, zmm17",
                "vfmadd231ps zmm2, zmm16, zmm17", "vfmadd231ps zmm3, zmm16, zmm17",
                "vfmadd231ps zmm4, zmm16, zmm17", "vfmadd231ps zmm5, zmm16, zmm17",
                "vfmadd231ps zmm6, zmm16, zmm17", "vfmadd231ps zmm7, zmm16, zmm17",
                "vfmadd231ps zmm8, zmm16, zmm17", "vfmadd231ps zmm9, zmm16, zmm17",
                "vfmadd231ps zmm10, zmm16, zmm17", "vfmadd231ps zmm11, zmm16, zmm17",
                "vfmadd231ps zmm12, zmm16, zmm17", "vfmadd231ps zmm13, zmm16, zmm17",
                "vfmadd231ps zmm14, zmm16, zmm17", "vfmadd231ps zmm15, zmm16, zmm17",
                "dec {n}",
                "jnz 2b",
                n = inout(reg) iterations.max(1) => _,
                out("zmm0") _, out("zmm1") _, out("zmm2") _, out("zmm3") _,
                out("zmm4") _, out("zmm5") _, out("zmm6") _, out("zmm7") _,
                out("zmm8") _, out("zmm9") _, out("zmm10") _, out("zmm11") _,
                out("zmm12") _, out("zmm13") _, out("zmm14") _, out("zmm15") _,
                out("zmm16") _, out("zmm17") _,
                options(nomem, nostack),
            );
        }
        iterations.max(1) * 16 * 16
    }

    /// `iterations` x 10 independent `vfmadd231ps ymm` (8 multiply-adds each).
    ///
    /// # Safety
    /// AVX2 + FMA present.
    #[target_feature(enable = "avx2,fma")]
    #[rustfmt::skip]
    pub(super) unsafe fn peak_fma256(iterations: u64) -> u64 {
        // SAFETY: register-only loop (no memory, no stack); the CPU has FMA.
        unsafe {
            asm!(
                "vxorps ymm14, ymm14, ymm14", "vxorps ymm15, ymm15, ymm15",
                "vxorps ymm0, ymm0, ymm0", "vxorps ymm1, ymm1, ymm1", "vxorps ymm2, ymm2, ymm2", "vxorps ymm3, ymm3, ymm3", "vxorps ymm4, ymm4, ymm4", "vxorps ymm5, ymm5, ymm5", "vxorps ymm6, ymm6, ymm6", "vxorps ymm7, ymm7, ymm7", "vxorps ymm8, ymm8, ymm8", "vxorps ymm9, ymm9, ymm9",
                "2:",
                "vfmadd231ps ymm0, ymm14, ymm15", "vfmadd231ps ymm1, ymm14, ymm15",
                "vfmadd231ps ymm2, ymm14, ymm15", "vfmadd231ps ymm3, ymm14, ymm15",
                "vfmadd231ps ymm4, ymm14, ymm15", "vfmadd231ps ymm5, ymm14, ymm15",
                "vfmadd231ps ymm6, ymm14, ymm15", "vfmadd231ps ymm7, ymm14, ymm15",
                "vfmadd231ps ymm8, ymm14, ymm15", "vfmadd231ps ymm9, ymm14, ymm15",
                "dec {n}",
                "jnz 2b",
                n = inout(reg) iterations.max(1) => _,
                out("ymm0") _, out("ymm1") _, out("ymm2") _, out("ymm3") _,
                out("ymm4") _, out("ymm5") _, out("ymm6") _, out("ymm7") _,
                out("ymm8") _, out("ymm9") _, out("ymm14") _, out("ymm15") _,
                options(nomem, nostack),
            );
        }
        iterations.max(1) * 10 * 8
    }
}

#[cfg(all(target_arch = "aarch64", target_endian = "little"))]
mod aarch64 {
    //! One register-only loop per instruction; the caller checks the CPU features.

    use std::arch::asm;

    /// `iterations` x 16 independent `udot v.4s` (16 multiply-adds each), registers only.
    ///
    /// # Safety
    /// NEON + dotprod present.
    #[target_feature(enable = "neon,dotprod")]
    #[rustfmt::skip]
    pub(super) unsafe fn peak_udot(iterations: u64) -> u64 {
        // SAFETY: register-only loop (no memory, no stack); the CPU has dotprod.
        unsafe {
            asm!(
                "movi v16.16b, #1", "movi v17.16b, #1",
                "movi v0.16b, #0", "movi v1.16b, #0", "movi v2.16b, #0", "movi v3.16b, #0", "movi v4.16b, #0", "movi v5.16b, #0", "movi v6.16b, #0", "movi v7.16b, #0",
                "movi v8.16b, #0", "movi v9.16b, #0", "movi v10.16b, #0", "movi v11.16b, #0", "movi v12.16b, #0", "movi v13.16b, #0", "movi v14.16b, #0", "movi v15.16b, #0",
                "2:",
                "udot v0.4s, v16.16b, v17.16b", "udot v1.4s, v16.16b, v17.16b",
                "udot v2.4s, v16.16b, v17.16b", "udot v3.4s, v16.16b, v17.16b",
                "udot v4.4s, v16.16b, v17.16b", "udot v5.4s, v16.16b, v17.16b",
                "udot v6.4s, v16.16b, v17.16b", "udot v7.4s, v16.16b, v17.16b",
                "udot v8.4s, v16.16b, v17.16b", "udot v9.4s, v16.16b, v17.16b",
                "udot v10.4s, v16.16b, v17.16b", "udot v11.4s, v16.16b, v17.16b",
                "udot v12.4s, v16.16b, v17.16b", "udot v13.4s, v16.16b, v17.16b",
                "udot v14.4s, v16.16b, v17.16b", "udot v15.4s, v16.16b, v17.16b",
                "subs {n}, {n}, #1",
                "b.ne 2b",
                n = inout(reg) iterations.max(1) => _,
                out("v0") _, out("v1") _, out("v2") _, out("v3") _,
                out("v4") _, out("v5") _, out("v6") _, out("v7") _,
                out("v8") _, out("v9") _, out("v10") _, out("v11") _,
                out("v12") _, out("v13") _, out("v14") _, out("v15") _,
                out("v16") _, out("v17") _,
                options(nomem, nostack),
            );
        }
        iterations.max(1) * 16 * 16
    }

    /// `iterations` x 8 independent `umull v.8h` + `uadalp v.4s` pairs (8 multiply-adds per
    /// pair), registers only: the NEON integer matcher's inner step.
    ///
    /// # Safety
    /// NEON present.
    #[target_feature(enable = "neon")]
    #[rustfmt::skip]
    pub(super) unsafe fn peak_umull_uadalp(iterations: u64) -> u64 {
        // SAFETY: register-only loop (no memory, no stack); the CPU has NEON.
        unsafe {
            asm!(
                "movi v16.16b, #1", "movi v17.16b, #1",
                "movi v0.16b, #0", "movi v1.16b, #0", "movi v2.16b, #0", "movi v3.16b, #0", "movi v4.16b, #0", "movi v5.16b, #0", "movi v6.16b, #0", "movi v7.16b, #0",
                "2:",
                "umull v8.8h, v16.8b, v17.8b", "uadalp v0.4s, v8.8h",
                "umull2 v9.8h, v16.16b, v17.16b", "uadalp v1.4s, v9.8h",
                "umull v10.8h, v16.8b, v17.8b", "uadalp v2.4s, v10.8h",
                "umull2 v11.8h, v16.16b, v17.16b", "uadalp v3.4s, v11.8h",
                "umull v12.8h, v16.8b, v17.8b", "uadalp v4.4s, v12.8h",
                "umull2 v13.8h, v16.16b, v17.16b", "uadalp v5.4s, v13.8h",
                "umull v14.8h, v16.8b, v17.8b", "uadalp v6.4s, v14.8h",
                "umull2 v15.8h, v16.16b, v17.16b", "uadalp v7.4s, v15.8h",
                "subs {n}, {n}, #1",
                "b.ne 2b",
                n = inout(reg) iterations.max(1) => _,
                out("v0") _, out("v1") _, out("v2") _, out("v3") _,
                out("v4") _, out("v5") _, out("v6") _, out("v7") _,
                out("v8") _, out("v9") _, out("v10") _, out("v11") _,
                out("v12") _, out("v13") _, out("v14") _, out("v15") _,
                out("v16") _, out("v17") _,
                options(nomem, nostack),
            );
        }
        iterations.max(1) * 8 * 8
    }

    /// `iterations` x 16 independent `fmla v.4s` (4 multiply-adds each).
    ///
    /// # Safety
    /// NEON present.
    #[target_feature(enable = "neon")]
    #[rustfmt::skip]
    pub(super) unsafe fn peak_fmla(iterations: u64) -> u64 {
        // SAFETY: register-only loop (no memory, no stack); the CPU has NEON.
        unsafe {
            asm!(
                "movi v16.16b, #0", "movi v17.16b, #0",
                "movi v0.16b, #0", "movi v1.16b, #0", "movi v2.16b, #0", "movi v3.16b, #0", "movi v4.16b, #0", "movi v5.16b, #0", "movi v6.16b, #0", "movi v7.16b, #0",
                "movi v8.16b, #0", "movi v9.16b, #0", "movi v10.16b, #0", "movi v11.16b, #0", "movi v12.16b, #0", "movi v13.16b, #0", "movi v14.16b, #0", "movi v15.16b, #0",
                "2:",
                "fmla v0.4s, v16.4s, v17.4s", "fmla v1.4s, v16.4s, v17.4s",
                "fmla v2.4s, v16.4s, v17.4s", "fmla v3.4s, v16.4s, v17.4s",
                "fmla v4.4s, v16.4s, v17.4s", "fmla v5.4s, v16.4s, v17.4s",
                "fmla v6.4s, v16.4s, v17.4s", "fmla v7.4s, v16.4s, v17.4s",
                "fmla v8.4s, v16.4s, v17.4s", "fmla v9.4s, v16.4s, v17.4s",
                "fmla v10.4s, v16.4s, v17.4s", "fmla v11.4s, v16.4s, v17.4s",
                "fmla v12.4s, v16.4s, v17.4s", "fmla v13.4s, v16.4s, v17.4s",
                "fmla v14.4s, v16.4s, v17.4s", "fmla v15.4s, v16.4s, v17.4s",
                "subs {n}, {n}, #1",
                "b.ne 2b",
                n = inout(reg) iterations.max(1) => _,
                out("v0") _, out("v1") _, out("v2") _, out("v3") _,
                out("v4") _, out("v5") _, out("v6") _, out("v7") _,
                out("v8") _, out("v9") _, out("v10") _, out("v11") _,
                out("v12") _, out("v13") _, out("v14") _, out("v15") _,
                out("v16") _, out("v17") _,
                options(nomem, nostack),
            );
        }
        iterations.max(1) * 16 * 4
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every probe this CPU can run (each kernel's own, and each descriptor kind's matching
    /// instruction) completes and gives a positive, finite rate.
    #[test]
    fn every_probe_runs_and_gives_a_rate() {
        for kernel in Kernel::available() {
            let peaks = PeakRates::measure(kernel);
            let rates = [peaks.madd, peaks.fma, peaks.matching(DescriptorKind::U8), peaks.matching(DescriptorKind::I2)];
            assert!(rates.iter().all(|r| r.is_finite() && *r > 0.0), "{kernel:?}: {rates:?}");
        }
    }
}
