//! Real-time settings of the control thread (from `[loop]`): SCHED_FIFO
//! priority, CPU affinity, `mlockall`. Each one is optional and falls back
//! with a warning when the process is not permitted (no CAP_SYS_NICE, no
//! LimitMEMLOCK): a sim run or an unprivileged test must still work.
//!
//! Only the calling thread is raised (`pthread_setschedparam` on
//! `pthread_self`), so vision and inference threads stay at normal priority.

use std::time::Duration;

use crate::config::LoopConfig;

/// Apply `[loop]`'s scheduling to the *calling* thread; returns a warning
/// for each setting that could not be applied.
pub fn apply_to_current_thread(cfg: &LoopConfig) -> Vec<String> {
    let mut warnings = Vec::new();
    if cfg.mlockall {
        // SAFETY: plain syscall with constant flags.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if rc != 0 {
            warnings.push(format!(
                "mlockall failed ({}); page faults may stall the loop (raise LimitMEMLOCK)",
                std::io::Error::last_os_error()
            ));
        }
    }
    if let Some(cpus) = &cfg.cpu_affinity {
        // SAFETY: cpu_set_t is plain data; zeroed is the empty set.
        let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
        for &c in cpus {
            // SAFETY: c < 1024 = CPU_SETSIZE (validated by the config).
            unsafe { libc::CPU_SET(c, &mut set) };
        }
        // SAFETY: pid 0 = the calling thread; set is a valid cpu_set_t.
        let rc =
            unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) };
        if rc != 0 {
            warnings.push(format!(
                "CPU affinity {cpus:?} not applied ({})",
                std::io::Error::last_os_error()
            ));
        }
    }
    if cfg.rt_priority > 0 {
        let param = libc::sched_param {
            sched_priority: i32::from(cfg.rt_priority),
        };
        // SAFETY: pthread_self() is the calling thread; param is valid.
        let rc =
            unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
        if rc != 0 {
            warnings.push(format!(
                "SCHED_FIFO priority {} not applied ({}); running with normal scheduling (needs CAP_SYS_NICE or LimitRTPRIO)",
                cfg.rt_priority,
                std::io::Error::from_raw_os_error(rc)
            ));
        }
    }
    warnings
}

/// CPU time consumed by the calling thread so far.
pub fn thread_cpu_time() -> Duration {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: ts is a valid, writable timespec.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unprivileged_settings_fall_back_with_warnings_not_errors() {
        let cfg = LoopConfig {
            rt_priority: 0,
            cpu_affinity: Some(vec![0]),
            mlockall: false,
            ..LoopConfig::default()
        };
        // Pinning to CPU 0 is allowed for anyone; nothing to warn about.
        assert!(apply_to_current_thread(&cfg).is_empty());
        let t0 = thread_cpu_time();
        let mut x = 0u64;
        for i in 0..1_000_000u64 {
            x = x.wrapping_add(i * i);
        }
        std::hint::black_box(x);
        assert!(thread_cpu_time() > t0);
    }
}
