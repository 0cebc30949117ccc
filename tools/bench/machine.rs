//! The machine a benchmark ran on, printed first by every benchmark of the workspace (included
//! with `#[path]`): figures from an AVX-512 machine and an AVX2-only one are not comparable.

/// `CPU: AMD EPYC 7B13, 2 logical cores, AVX2 + FMA, no AVX-512`.
pub fn describe() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = info
        .lines()
        .find_map(|l| {
            l.strip_prefix("model name")?
                .split_once(':')
                .map(|(_, m)| m.trim())
        })
        .unwrap_or("unknown CPU");
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    #[cfg(target_arch = "x86_64")]
    let simd = {
        let avx2 = std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma");
        let avx512 = std::is_x86_feature_detected!("avx512f");
        format!(
            "{}, {}",
            if avx2 { "AVX2 + FMA" } else { "no AVX2" },
            if avx512 { "AVX-512F" } else { "no AVX-512" }
        )
    };
    #[cfg(not(target_arch = "x86_64"))]
    let simd = String::from("not x86-64");
    format!("CPU: {model}, {cores} logical cores, {simd}")
}
