//! Process-wide malloc settings for the learners (glibc on Linux only).
//! burn's Flex backend allocates a fresh buffer for nearly every tensor
//! op, and at our sizes (0.1-2 MB per activation) glibc's defaults hand
//! each one back to the kernel when it is freed (mmap'd chunks, and trims
//! of the heap top), so the next op page-faults the same memory in again:
//! in a profile of the throughput bench's fixed CIMRL updates ~17% of
//! the samples were page faults, most under `FlexTensor::empty`. Raising the mmap threshold to glibc's
//! maximum (32 MB) and the trim threshold to 512 MB keeps that memory in
//! the process for reuse. Only the allocator's reuse changes, never a
//! value: every digest of the throughput bench is the same with and
//! without it. The cost is a resident set that stays near its peak.

use std::sync::Once;

/// Applies the settings once per process (later calls do nothing).
pub fn tune_allocator() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        #[cfg(all(target_os = "linux", target_env = "gnu"))]
        // SAFETY: mallopt only sets allocator parameters; glibc takes its
        // own lock, so other threads may allocate meanwhile.
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
            libc::mallopt(libc::M_TRIM_THRESHOLD, 512 << 20);
        }
    });
}
