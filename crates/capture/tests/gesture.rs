//! Gesture detection on synthetic `gyro.z` traces sampled every 25 ms, as
//! the log block delivers them.

use lhgeo_capture::{GestureDetector, GestureOptions, Trigger};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const DT: f64 = 0.025;

/// Resting-hand noise: a few °/s of both signs.
fn noise(rng: &mut ChaCha8Rng) -> f64 {
    rng.random_range(-6.0..6.0)
}

/// Run `rate(t)` (°/s) from 0 to `until` at 25 ms, starting at `offset`;
/// returns every trigger.
fn run(rate: impl Fn(f64, &mut ChaCha8Rng) -> f64, until: f64, offset: f64, seed: u64) -> Vec<Trigger> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut d = GestureDetector::new(GestureOptions::default());
    let mut out = Vec::new();
    let mut t = offset;
    while t < until {
        let r = rate(t, &mut rng);
        if let Some(tr) = d.push(t, r) {
            out.push(tr);
        }
        t += DT;
    }
    out
}

/// A flick back and forth: one period of 500·sin over 150 ms, starting at `t0`.
fn flick(t: f64, t0: f64) -> Option<f64> {
    let x = t - t0;
    (0.0..0.15).contains(&x).then(|| 500.0 * (std::f64::consts::TAU * x / 0.15).sin())
}

#[test]
fn twist_then_still_triggers_once() {
    for (k, offset) in [0.0, 0.008, 0.017].into_iter().enumerate() {
        let trace = |t: f64, rng: &mut ChaCha8Rng| flick(t, 1.0).unwrap_or_else(|| noise(rng));
        let tr = run(trace, 4.0, offset, k as u64);
        assert_eq!(tr.len(), 1, "offset {offset}: {tr:?}");
        // Still for ≥ 0.5 s after the flick ends (1.15 s), less than 1 s after it began.
        assert!(tr[0].t_s >= 1.15 + 0.5 - DT && tr[0].t_s < 2.0, "{tr:?}");
        assert!(tr[0].twist_s >= 1.0 && tr[0].twist_s < 1.1);
    }
}

#[test]
fn two_gestures_give_two_triggers() {
    let trace = |t: f64, rng: &mut ChaCha8Rng| flick(t, 1.0).or_else(|| flick(t, 3.0)).unwrap_or_else(|| noise(rng));
    let tr = run(trace, 5.0, 0.0, 7);
    assert_eq!(tr.len(), 2, "{tr:?}");
    assert!(tr[0].t_s < 2.0 && tr[1].t_s > 3.0);
}

#[test]
fn a_slow_turn_does_not_trigger() {
    // A deliberate quarter turn at 120 °/s and back, then rest.
    let trace = |t: f64, rng: &mut ChaCha8Rng| match t {
        t if (1.0..1.75).contains(&t) => 120.0,
        t if (1.75..2.5).contains(&t) => -120.0,
        _ => noise(rng),
    };
    assert!(run(trace, 5.0, 0.0, 1).is_empty());
}

#[test]
fn a_fast_turn_one_way_does_not_trigger() {
    // 400 °/s for half a second (carrying the drone round a corner), then rest.
    let trace = |t: f64, rng: &mut ChaCha8Rng| if (1.0..1.5).contains(&t) { 400.0 } else { noise(rng) };
    assert!(run(trace, 4.0, 0.0, 2).is_empty());
}

#[test]
fn a_twist_without_stillness_does_not_trigger() {
    // The flick, then the hand keeps moving the drone for 2 s, then rest.
    let trace = |t: f64, rng: &mut ChaCha8Rng| {
        flick(t, 1.0).unwrap_or_else(|| {
            if (1.15..3.15).contains(&t) {
                150.0 * (t * 9.0).sin() + noise(rng)
            } else {
                noise(rng)
            }
        })
    };
    assert!(run(trace, 6.0, 0.0, 3).is_empty());
}

#[test]
fn the_same_twist_with_the_still_part_cut_short_does_not_trigger() {
    // Still for only 0.3 s after the flick, then moving again.
    let trace = |t: f64, rng: &mut ChaCha8Rng| {
        flick(t, 1.0).unwrap_or_else(|| if (1.45..3.0).contains(&t) { 100.0 + noise(rng) } else { noise(rng) })
    };
    assert!(run(trace, 5.0, 0.0, 4).is_empty());
}

#[test]
fn detector_state_round_trips_through_serde() {
    let mut d = GestureDetector::default();
    d.push(0.0, 5.0);
    d.push(0.025, 400.0);
    let back: GestureDetector = serde_json::from_str(&serde_json::to_string(&d).unwrap()).unwrap();
    assert_eq!(back, d);
}

#[test]
fn a_biased_gyro_still_sees_the_flick() {
    // At rest this gyro reads a steady +4 or −4 °/s; the flick must still count.
    for bias in [4.0, -4.0] {
        let trace = move |t: f64, _: &mut ChaCha8Rng| flick(t, 1.0).unwrap_or(bias);
        assert_eq!(run(trace, 3.0, 0.0, 5).len(), 1, "bias {bias}");
    }
}
