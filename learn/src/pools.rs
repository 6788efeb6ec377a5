//! One-thread rayon pools for the learners' data-parallel groups (a
//! batch split into fixed groups, each with its own forward and backward).
//! burn's Flex backend splits a large matmul across every thread of the
//! current pool; a group running in a one-thread pool of its own keeps
//! its matmuls on one core, so two groups run side by side instead of
//! contending for both cores. gemm never splits the summed dimension, so
//! which pool runs a group does not change a value. Under a one-thread
//! pool (a user's `--threads 1`, the benches' one-core rows) groups run
//! inline, one after the other, so no extra thread is ever added.

use std::sync::OnceLock;

/// Runs `f` as group `k`: in that group's one-thread pool when the
/// current pool has more than one thread, inline otherwise.
pub fn in_group<R: Send>(k: usize, f: impl FnOnce() -> R + Send) -> R {
    if rayon::current_num_threads() > 1 {
        group_pool(k).install(f)
    } else {
        f()
    }
}

/// The one-thread pool of group `k` (two pools, alternating by `k`).
fn group_pool(k: usize) -> &'static rayon::ThreadPool {
    static POOLS: OnceLock<[rayon::ThreadPool; 2]> = OnceLock::new();
    let pools = POOLS.get_or_init(|| [one_thread_pool(), one_thread_pool()]);
    &pools[k % 2]
}

fn one_thread_pool() -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("a one-thread rayon pool")
}

/// Whether a group-count setting (`train.shards`, `update_shards`) is the
/// one-pass default: configs leave it out of their serialized form then,
/// so the checkpoint keys of one-pass configs stay what they were.
pub(crate) fn is_one_pass(groups: &usize) -> bool {
    *groups == 1
}
