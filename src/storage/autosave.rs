//! When to autosave: a pure, clock-free policy the page's autosave hook
//! drives with timestamps.
//!
//! The rules:
//! * every change is saved; changes closer together than `quiet_ms` are
//!   coalesced into one save, taken `quiet_ms` after the last of them;
//! * a steady stream of changes (continuous capture adds a sample every
//!   fraction of a second) still saves at least every `max_wait_ms`;
//! * one save at a time; changes made while a save runs are saved after it,
//!   so the last change is never dropped;
//! * after a failed save the next attempt waits at least `retry_ms`, so a
//!   full disk is not hammered, but the change stays pending;
//! * [`Autosave::flush`] saves at once (the page is being hidden or closed).
//!
//! The hook's loop: on every change call [`Autosave::changed`]; arm a timer
//! for [`Autosave::deadline`]; when it fires call [`Autosave::poll`]; if that
//! hands out a [`SaveTicket`], save the *current* state and report the
//! outcome with [`Autosave::finished`], then re-arm from `deadline()`.

/// Timing of the policy, in milliseconds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AutosavePolicy {
    /// Quiet time after the last change before saving.
    pub quiet_ms: f64,
    /// Longest time a change waits while changes keep coming.
    pub max_wait_ms: f64,
    /// Shortest time between a failed save and the next attempt.
    pub retry_ms: f64,
}

impl Default for AutosavePolicy {
    fn default() -> Self {
        AutosavePolicy { quiet_ms: 300.0, max_wait_ms: 2_000.0, retry_ms: 5_000.0 }
    }
}

/// Permission to run one save; it covers every change counted so far.
#[derive(Debug, PartialEq, Eq)]
#[must_use = "a ticket must be handed back through Autosave::finished"]
pub struct SaveTicket {
    covers: u64,
}

impl SaveTicket {
    /// Number of changes (since the policy was created) this save includes.
    pub fn covers(&self) -> u64 {
        self.covers
    }
}

/// State of the autosave policy for one open session.
#[derive(Clone, Debug)]
pub struct Autosave {
    policy: AutosavePolicy,
    /// Changes counted so far.
    changes: u64,
    /// Changes known to be on disk.
    saved: u64,
    /// Whether a save is running.
    in_flight: bool,
    /// When the oldest unsaved change was made.
    first_unsaved_ms: Option<f64>,
    last_change_ms: f64,
    /// No attempt before this time (after a failure).
    not_before_ms: f64,
}

impl Autosave {
    pub fn new(policy: AutosavePolicy) -> Self {
        Autosave {
            policy,
            changes: 0,
            saved: 0,
            in_flight: false,
            first_unsaved_ms: None,
            last_change_ms: f64::NEG_INFINITY,
            not_before_ms: f64::NEG_INFINITY,
        }
    }

    /// The session changed at `now_ms`.
    pub fn changed(&mut self, now_ms: f64) {
        self.changes += 1;
        self.last_change_ms = now_ms;
        self.first_unsaved_ms.get_or_insert(now_ms);
    }

    /// Whether some change is not on disk yet (also while its save runs):
    /// what a "saved" indicator and a leave-page warning need.
    pub fn is_dirty(&self) -> bool {
        self.changes > self.saved
    }

    /// Whether a save is running.
    pub fn is_saving(&self) -> bool {
        self.in_flight
    }

    /// When [`poll`](Self::poll) would next hand out a ticket; `None` when
    /// there is nothing to save or a save is running (its
    /// [`finished`](Self::finished) will tell).
    pub fn deadline(&self) -> Option<f64> {
        if self.in_flight || !self.is_dirty() {
            return None;
        }
        let first = self.first_unsaved_ms.unwrap_or(self.last_change_ms);
        let debounced = (self.last_change_ms + self.policy.quiet_ms).min(first + self.policy.max_wait_ms);
        Some(debounced.max(self.not_before_ms))
    }

    /// A ticket if a save is due at `now_ms`.
    pub fn poll(&mut self, now_ms: f64) -> Option<SaveTicket> {
        match self.deadline() {
            Some(due) if now_ms >= due => Some(self.start()),
            _ => None,
        }
    }

    /// A ticket now, whatever the timing, if anything is unsaved and no save
    /// is running (the page is being hidden: save what there is).
    pub fn flush(&mut self) -> Option<SaveTicket> {
        if !self.in_flight && self.is_dirty() {
            Some(self.start())
        } else {
            None
        }
    }

    /// The save of `ticket` ended at `now_ms`; `ok` says whether it reached
    /// the disk.
    pub fn finished(&mut self, ticket: SaveTicket, ok: bool, now_ms: f64) {
        self.in_flight = false;
        if ok {
            self.saved = self.saved.max(ticket.covers);
            self.not_before_ms = f64::NEG_INFINITY;
            // Changes made while the save ran are now the oldest unsaved
            // ones; their wait starts from when the save ended.
            self.first_unsaved_ms = if self.is_dirty() { Some(now_ms) } else { None };
        } else {
            self.not_before_ms = now_ms + self.policy.retry_ms;
        }
    }

    fn start(&mut self) -> SaveTicket {
        self.in_flight = true;
        SaveTicket { covers: self.changes }
    }
}

impl Default for Autosave {
    fn default() -> Self {
        Autosave::new(AutosavePolicy::default())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn policy() -> AutosavePolicy {
        AutosavePolicy { quiet_ms: 300.0, max_wait_ms: 2_000.0, retry_ms: 5_000.0 }
    }

    #[test]
    fn nothing_to_save_until_a_change() {
        let mut a = Autosave::new(policy());
        assert!(!a.is_dirty());
        assert_eq!(a.deadline(), None);
        assert_eq!(a.poll(1e9), None);
        assert_eq!(a.flush(), None);
    }

    #[test]
    fn changes_within_the_quiet_time_make_one_save() {
        let mut a = Autosave::new(policy());
        a.changed(0.0);
        a.changed(100.0);
        a.changed(250.0);
        assert_eq!(a.deadline(), Some(550.0));
        assert_eq!(a.poll(549.0), None);
        let t = a.poll(550.0).expect("due");
        assert_eq!(t.covers(), 3);
        assert!(a.is_saving() && a.is_dirty());
        a.finished(t, true, 560.0);
        assert!(!a.is_dirty());
        assert_eq!(a.deadline(), None);
    }

    #[test]
    fn a_steady_stream_still_saves_every_max_wait() {
        let mut a = Autosave::new(policy());
        let mut saves = 0;
        let mut t_ms = 0.0;
        while t_ms < 10_000.0 {
            a.changed(t_ms);
            if let Some(t) = a.poll(t_ms) {
                saves += 1;
                a.finished(t, true, t_ms);
            }
            t_ms += 100.0;
        }
        // Every 100 ms a change, never 300 ms of quiet: saves come from max_wait alone.
        assert!((4..=5).contains(&saves), "{saves} saves");
    }

    #[test]
    fn a_change_during_a_save_is_saved_after_it() {
        let mut a = Autosave::new(policy());
        a.changed(0.0);
        let first = a.poll(300.0).expect("due");
        a.changed(350.0);
        // One save at a time.
        assert_eq!(a.poll(10_000.0), None);
        assert_eq!(a.flush(), None);
        a.finished(first, true, 400.0);
        assert!(a.is_dirty(), "the change made during the save is still pending");
        assert_eq!(a.deadline(), Some(650.0));
        let second = a.poll(650.0).expect("the last change is saved");
        assert_eq!(second.covers(), 2);
        a.finished(second, true, 700.0);
        assert!(!a.is_dirty());
    }

    #[test]
    fn a_failed_save_is_retried_after_the_retry_time() {
        let mut a = Autosave::new(policy());
        a.changed(0.0);
        let t = a.poll(300.0).expect("due");
        a.finished(t, false, 310.0);
        assert!(a.is_dirty());
        assert_eq!(a.deadline(), Some(5_310.0));
        // A new change does not bypass the back-off.
        a.changed(1_000.0);
        assert_eq!(a.poll(1_300.0), None);
        let retry = a.poll(5_310.0).expect("retried");
        assert_eq!(retry.covers(), 2);
        a.finished(retry, true, 5_320.0);
        assert!(!a.is_dirty());
    }

    #[test]
    fn flush_ignores_the_timing() {
        let mut a = Autosave::new(policy());
        a.changed(0.0);
        let t = a.flush().expect("unsaved change");
        assert_eq!(t.covers(), 1);
        a.finished(t, true, 5.0);
        assert_eq!(a.flush(), None);
    }
}
