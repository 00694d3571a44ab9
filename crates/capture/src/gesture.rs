//! Hands-free trigger: a quick twist of the drone about its vertical axis,
//! back and forth, then holding it still, read from the gyro's z rate
//! (`gyro.z`, °/s, logged every 25 ms).
//!
//! The rule is the one of cflib's `UserActionDetector`
//! (`cflib/localization/user_action_detector.py`, branch
//! `krichardsson/umwelt` of bitcraze/crazyflie-lib-python; spec solver.md
//! §6.4), written here from its description, on the caller's timestamps
//! rather than the host's wall clock:
//!
//! * a **twist** one way: the rate goes beyond `twist_deg_s` (300 °/s) within
//!   `reversal_s` (0.1 s) of having been below `still_deg_s` (30 °/s) in that
//!   direction — a flick, not a steady turn; a twist **each way**, within
//!   `pair_s` (0.3 s) of each other;
//! * **still**: `|rate| < still_deg_s` (30 °/s) with no `|rate| >
//!   moving_deg_s` (50 °/s) for at least `still_s` (0.5 s);
//! * the trigger fires when the still condition is met less than
//!   `max_twist_to_still_s` (1.0 s) after the first twist; then every event
//!   is forgotten, so one gesture gives one trigger.
//!
//! A slow turn never passes 300 °/s; a twist followed by more handling never
//! becomes still in time; neither triggers.
//!
//! One deliberate difference: cflib starts a twist's 0.1 s from the last
//! reading of the *opposite sign*, so a gyro with a small bias (always a few
//! °/s one way at rest) never registers the first twist of a flick from
//! rest. Counting from the last reading below the still rate in that
//! direction keeps the "quick" requirement (0 to 300 °/s in 0.1 s) and
//! works with a biased gyro.

use serde::{Deserialize, Serialize};

/// Thresholds of the gesture (module docs); defaults are cflib's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GestureOptions {
    /// Rate a twist must exceed, °/s. Default 300.
    pub twist_deg_s: f64,
    /// Longest time from the opposite sign to beyond the twist rate, s. Default 0.1.
    pub reversal_s: f64,
    /// Longest time between the two twists, s. Default 0.3.
    pub pair_s: f64,
    /// Rate above which the drone counts as moving, °/s. Default 50.
    pub moving_deg_s: f64,
    /// Rate below which the drone counts as still, °/s. Default 30.
    pub still_deg_s: f64,
    /// How long it must stay still, s. Default 0.5.
    pub still_s: f64,
    /// Longest time from the first twist to the end of the stillness, s. Default 1.0.
    pub max_twist_to_still_s: f64,
}

impl Default for GestureOptions {
    fn default() -> Self {
        GestureOptions {
            twist_deg_s: 300.0,
            reversal_s: 0.1,
            pair_s: 0.3,
            moving_deg_s: 50.0,
            still_deg_s: 30.0,
            still_s: 0.5,
            max_twist_to_still_s: 1.0,
        }
    }
}

/// A detected gesture.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trigger {
    /// When the still condition was met (take the sample now), s.
    pub t_s: f64,
    /// When the twist began, s.
    pub twist_s: f64,
}

/// Gesture detector over a gyro trace (module docs). State: serde, `Clone`, `PartialEq`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GestureDetector {
    opts: GestureOptions,
    /// Last time the rate was not fast the negative / positive way
    /// (`> -still_deg_s` / `< still_deg_s`).
    last_not_negative_s: Option<f64>,
    last_not_positive_s: Option<f64>,
    /// Last twist to negative / positive rates.
    twist_negative_s: Option<f64>,
    twist_positive_s: Option<f64>,
    /// Last time the rate was above `moving_deg_s`.
    last_moving_s: Option<f64>,
    /// First reading (stillness before it is unknown).
    first_s: Option<f64>,
    /// Last time the still condition held.
    still_s: Option<f64>,
}

impl GestureDetector {
    /// A detector with these thresholds.
    pub fn new(opts: GestureOptions) -> Self {
        GestureDetector { opts, ..Default::default() }
    }

    /// Forget every event (e.g. after a reconnect).
    pub fn reset(&mut self) {
        *self = GestureDetector::new(self.opts.clone());
    }

    /// Feed one reading: `t_s` its time (any monotonic clock, s; the log
    /// block's timestamp is steadier than the receive time), `rate` the z
    /// rate in °/s. Returns the trigger when this reading completes a gesture.
    pub fn push(&mut self, t_s: f64, rate_deg_s: f64) -> Option<Trigger> {
        if !(t_s.is_finite() && rate_deg_s.is_finite()) {
            return None;
        }
        let o = &self.opts;
        let within = |since: Option<f64>, limit: f64| since.is_some_and(|s| t_s - s < limit);
        if rate_deg_s < -o.twist_deg_s && within(self.last_not_negative_s, o.reversal_s) {
            self.twist_negative_s = Some(t_s);
        }
        if rate_deg_s > o.twist_deg_s && within(self.last_not_positive_s, o.reversal_s) {
            self.twist_positive_s = Some(t_s);
        }
        if rate_deg_s > -o.still_deg_s {
            self.last_not_negative_s = Some(t_s);
        }
        if rate_deg_s < o.still_deg_s {
            self.last_not_positive_s = Some(t_s);
        }
        let first = *self.first_s.get_or_insert(t_s);
        if rate_deg_s.abs() > o.moving_deg_s {
            self.last_moving_s = Some(t_s);
        }
        let quiet_since = self.last_moving_s.unwrap_or(first);
        if rate_deg_s.abs() < o.still_deg_s && t_s - quiet_since >= o.still_s {
            self.still_s = Some(t_s);
        }
        let (Some(neg), Some(pos), Some(still)) = (self.twist_negative_s, self.twist_positive_s, self.still_s) else {
            return None;
        };
        let twist = neg.min(pos);
        let after = still - twist;
        if (neg - pos).abs() < o.pair_s && after > 0.0 && after < o.max_twist_to_still_s {
            self.reset();
            return Some(Trigger { t_s, twist_s: twist });
        }
        None
    }
}
