//! Keeping a trial worker and its sidecar on one core.
//!
//! A runtime and its sidecar take turns (lockstep), so one core is enough for the pair. Two
//! workers left to the scheduler on 2 cores keep moving their four threads between the cores and
//! wake each other across them (~25 µs a wake-up on these VMs); pinned, each pair hands its core
//! back and forth with `sched_yield` (see `ipc::Doorbell::wait`): 2 workers measured 1.58× one
//! worker instead of 1.26× (medians, README "Performance"). A sidecar inherits the affinity of the thread that starts it.

/// The CPUs this process may run on (its affinity mask: taskset, cgroups), in order.
pub fn allowed_cpus() -> std::io::Result<Vec<usize>> {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; the call fills it for this thread.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    if unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: CPU_ISSET reads the set filled above; the index is below CPU_SETSIZE.
    Ok((0..libc::CPU_SETSIZE as usize).filter(|&cpu| unsafe { libc::CPU_ISSET(cpu, &set) }).collect())
}

thread_local! {
    // Read once per thread: workers are pinned before they start their sidecar and first wait.
    static PINNED: bool = allowed_cpus().is_ok_and(|cpus| cpus.len() == 1);
}

/// Whether the calling thread may run on one CPU only (as it was when it first asked). Only then
/// does a waiter beside its partner yield to it: unpinned, sleeping lets the scheduler move the
/// wakee to an idle core (yielding there measured one worker 20 % slower).
pub fn current_thread_is_pinned() -> bool {
    PINNED.with(|p| *p)
}

/// Pins the calling thread, and so the processes it starts from now on, to the `index`-th allowed
/// CPU (modulo their number). Returns the CPU.
pub fn pin_current_thread(index: usize) -> std::io::Result<usize> {
    let cpus = allowed_cpus()?;
    let Some(&cpu) = cpus.get(index % cpus.len().max(1)) else {
        return Err(std::io::Error::other("no CPU in this process's affinity mask"));
    };
    // SAFETY: as above; the set holds one CPU the process may use.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    unsafe { libc::CPU_SET(cpu, &mut set) };
    if unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(cpu)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pinned_thread_runs_on_its_cpu_and_its_children_inherit_it() {
        let cpus = allowed_cpus().unwrap();
        assert!(!cpus.is_empty());
        let before = cpus.clone();
        let last = cpus.len() - 1;
        std::thread::spawn(move || {
            let cpu = pin_current_thread(last + cpus.len()).unwrap();
            assert_eq!(cpu, cpus[last], "the index wraps around the allowed CPUs");
            assert_eq!(allowed_cpus().unwrap(), vec![cpu]);
            // SAFETY: no preconditions.
            assert_eq!(unsafe { libc::sched_getcpu() } as usize, cpu);
            let out = std::process::Command::new("sh").arg("-c").arg("grep Cpus_allowed_list /proc/self/status").output().unwrap();
            let text = String::from_utf8_lossy(&out.stdout);
            assert_eq!(text.split_whitespace().last(), Some(cpu.to_string().as_str()), "{text}");
        })
        .join()
        .unwrap();
        assert_eq!(allowed_cpus().unwrap(), before, "other threads keep their mask");
    }
}
