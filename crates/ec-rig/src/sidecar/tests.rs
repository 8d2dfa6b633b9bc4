//! Unit tests of [`super`].

use super::*;

const PLAIN: Patience = Patience { liveness: Duration::from_millis(1000), limit: Duration::from_secs(10) };

fn ms(n: u64) -> Duration {
    Duration::from_millis(n)
}

#[test]
fn a_stopped_sidecar_is_reported_after_the_liveness_time() {
    let mut watch = Watch::new(PLAIN);
    assert_eq!(watch.judge(ms(400), || panic!("no /proc read before half-way")), None);
    assert_eq!(watch.judge(ms(900), || Some(('T', 5))), None);
    assert_eq!(watch.judge(ms(1010), || Some(('T', 5))), Some((ms(1000), "it is stopped")));
}

#[test]
fn an_idle_sidecar_is_reported_after_the_liveness_time() {
    let mut watch = Watch::new(PLAIN);
    assert_eq!(watch.judge(ms(510), || Some(('S', 7))), None);
    assert_eq!(watch.judge(ms(1005), || Some(('S', 7))), None); // idle for under half the window
    assert_eq!(watch.judge(ms(1015), || Some(('S', 7))).map(|v| v.0), Some(ms(1000)));
}

#[test]
fn a_busy_sidecar_gets_the_commands_limit() {
    // Runnable, or sleeping between bursts of CPU (a renderer's worker threads): not reported.
    let mut watch = Watch::new(PLAIN);
    let mut cpu = 0;
    for t in (510..10_000).step_by(10) {
        let state = if t % 100 < 50 { 'R' } else { 'S' };
        cpu += u64::from(t % 200 == 0);
        assert_eq!(watch.judge(ms(t), || Some((state, cpu))), None, "at {t} ms");
    }
    assert_eq!(watch.judge(ms(10_010), || Some(('R', cpu))), Some((ms(10_000), "alive but still working on it")));
}

#[test]
fn a_sidecar_whose_threads_use_cpu_while_its_main_thread_sleeps_is_busy() {
    let mut watch = Watch::new(PLAIN);
    for (i, t) in (510..5000).step_by(10).enumerate() {
        assert_eq!(watch.judge(ms(t), || Some(('S', i as u64 / 10))), None, "at {t} ms");
    }
}

#[test]
fn renders_get_longer_limits_than_plain_steps_and_the_first_render_the_longest() {
    let plain = patience_for(0, true);
    let first = patience_for(command_flags::RENDER, false);
    let later = patience_for(command_flags::RENDER | command_flags::PRIVILEGED, true);
    assert_eq!((plain.limit, first.limit, later.limit), (BUSY_STEP_TIMEOUT, FIRST_RENDER_TIMEOUT, RENDER_TIMEOUT));
    assert_eq!(patience_for(command_flags::PRIVILEGED, false).limit, BUSY_STEP_TIMEOUT);
    assert!(first.limit > later.limit && later.limit > plain.limit);
    // A stopped or idle sidecar is reported after 1 s whatever the command.
    assert!([plain, first, later].iter().all(|p| p.liveness == Duration::from_secs(1)));
}

#[test]
fn proc_sample_reads_this_process() {
    let (state, _) = proc_sample(std::process::id()).unwrap();
    assert!("RSD".contains(state), "{state}"); // the main thread waits for the test threads
    assert!(proc_sample(u32::MAX).is_none());
}
