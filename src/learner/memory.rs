//! Whether a run fits in the machine's memory, checked before its buffers
//! are allocated: a run that does not fit would otherwise abort (Rust's
//! allocator does not return errors) minutes or hours in, or be killed by
//! the kernel.
//!
//! Each kind of agent estimates its own needs ([`super::LearnerKind::memory`]):
//! the replay exactly (it is allocated whole at the start), and for an
//! update a *lower bound*, the activations its forward pass must hold for
//! the backward one, without the many temporaries around them. A run is
//! refused only when even that does not fit in the memory available now
//! (`MemAvailable` of /proc/meminfo, within a cgroup's limit), so that no
//! run that would fit is refused; a run that passes may still need more.

/// What a run needs at least, part by part, in bytes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MemoryEstimate {
    pub parts: Vec<(&'static str, u64)>,
}

impl MemoryEstimate {
    pub fn total(&self) -> u64 {
        self.parts
            .iter()
            .map(|(_, b)| b)
            .fold(0u64, |a, b| a.saturating_add(*b))
    }
}

#[derive(Debug, thiserror::Error)]
#[error(
    "the run needs at least {} ({}), but the machine has {} available: \
     lower train.env_steps (the replay holds them all, up to a million) or train.batch x train.seq_len, \
     or use a smaller model",
    gib(.needed.total()),
    .needed.parts.iter().map(|(name, b)| format!("{name} {}", gib(*b))).collect::<Vec<_>>().join(", "),
    gib(*.available)
)]
pub struct MemoryError {
    pub needed: MemoryEstimate,
    pub available: u64,
}

/// `bytes` as GiB with two decimals (MiB below one GiB).
pub fn gib(bytes: u64) -> String {
    let b = bytes as f64;
    if b >= (1u64 << 30) as f64 {
        format!("{:.2} GiB", b / (1u64 << 30) as f64)
    } else {
        format!("{:.1} MiB", b / (1u64 << 20) as f64)
    }
}

/// The memory available to this process now: MemAvailable, within the
/// cgroup's limit when one is set; `None` where neither can be read (then
/// nothing is refused).
pub fn available_bytes() -> Option<u64> {
    let meminfo = std::fs::read_to_string("/proc/meminfo").ok()?;
    let available = meminfo
        .lines()
        .find_map(|line| line.strip_prefix("MemAvailable:"))
        .and_then(|rest| rest.trim().trim_end_matches("kB").trim().parse::<u64>().ok())?
        .saturating_mul(1024);
    let limit = std::fs::read_to_string("/sys/fs/cgroup/memory.max")
        .ok()
        .and_then(|text| text.trim().parse::<u64>().ok());
    let used = std::fs::read_to_string("/sys/fs/cgroup/memory.current")
        .ok()
        .and_then(|text| text.trim().parse::<u64>().ok());
    Some(match (limit, used) {
        (Some(limit), Some(used)) => available.min(limit.saturating_sub(used)),
        _ => available,
    })
}

/// The most memory this process has held resident so far (`VmHWM` of
/// /proc/self/status, in bytes); `None` where it cannot be read.
pub fn peak_resident_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status
        .lines()
        .find_map(|line| line.strip_prefix("VmHWM:"))
        .and_then(|rest| rest.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map(|kb| kb.saturating_mul(1024))
}

/// Refuses `needed` when it exceeds `available`.
pub fn check(needed: MemoryEstimate, available: Option<u64>) -> Result<(), MemoryError> {
    match available {
        Some(available) if needed.total() > available => Err(MemoryError { needed, available }),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_peak_resident_memory_is_read() {
        let before = peak_resident_bytes().expect("Linux's /proc/self/status");
        let held = vec![1u8; 64 << 20];
        let after = peak_resident_bytes().unwrap();
        assert!(after >= before && after >= 64 << 20, "{before} then {after}");
        drop(held);
    }

    #[test]
    fn a_run_is_refused_only_beyond_what_is_available_and_the_message_itemises_it() {
        let needed = MemoryEstimate {
            parts: vec![("replay", 3 << 30), ("update", 512 << 20)],
        };
        assert!(check(needed.clone(), Some(4 << 30)).is_ok());
        assert!(check(needed.clone(), None).is_ok());
        let err = check(needed, Some(2 << 30)).unwrap_err().to_string();
        assert!(
            err.contains("at least 3.50 GiB (replay 3.00 GiB, update 512.0 MiB)") && err.contains("2.00 GiB available"),
            "{err}"
        );
        assert!(available_bytes().is_some_and(|b| b > 0), "this is Linux");
    }
}
