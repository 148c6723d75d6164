//! What the operating system says about memory: how much is available
//! (the guards that refuse jobs too large to fit) and this process's peak.

/// MemAvailable from /proc/meminfo, where there is one.
pub fn available_memory() -> Option<u64> {
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = info.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// A need of `bytes` that does not fit the available memory: the need and
/// what is available, in MiB (for the guards that refuse such jobs).
pub fn shortfall(bytes: u64) -> Option<(u64, u64)> {
    available_memory().filter(|&available| bytes > available).map(|available| (bytes >> 20, available >> 20))
}

/// Peak resident set size of this process (VmHWM), where the OS reports it.
pub fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}
