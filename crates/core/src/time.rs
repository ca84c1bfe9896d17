//! Time in one place: the rates Beckon takes when a recording, a source or a file states none,
//! and the only conversions between frame indices and seconds.
//!
//! Two different things can go unstated, and they are two named values, not one:
//! - **a recording's frame rate** ([`RELEASE_RATE_HZ`]): the authors' release has no frame
//!   times, and neither do datasets made like it; their frames are taken at the release's
//!   measured rate, everywhere a recording's time is needed (features, protocols, trials,
//!   stresses, `replay`, `label`);
//! - **a model's step rate** ([`MODEL_CLOCK_HZ`]): the 10 Hz clock the default recipe steps on,
//!   which is also what a checkpoint that declares no rate was stepped at, and what the
//!   frame-count engagement rules of older checkpoints counted in.
//!
//! A source whose frames carry no rate at all (a video without one, a live topic before its
//! second frame) is read at [`UNSTATED_SOURCE_RATE_HZ`]; a folder of stills without `--fps` at
//! [`STILLS_RATE_HZ`].

/// The release's frame rate, in frames per second. It has no timestamps; the walking cadence
/// of its people gives a step period of 14.9 frames (median over 30 walking tracks, sessions'
/// quartiles 10.5-16.1), which at a free walking cadence of 1.7-2.0 steps/s is 25-30 fps:
/// 27.6 at the midpoint, taken as 28 (docs/history.md, "The release's frame rate"). The rate of
/// every recording that carries no frame times.
pub const RELEASE_RATE_HZ: f64 = 28.0;

/// The spread of [`RELEASE_RATE_HZ`], in frames per second (the cadence's 1.7-2.0 steps/s).
pub const RELEASE_RATE_SPREAD_HZ: (f64, f64) = (25.0, 30.0);

/// The model clock, in steps per second: the default recipe's (models/README.md, "The model's
/// clock"), the rate of a checkpoint that declares none (files written before rates were
/// recorded were stepped so), and the rate the frame-count rules of older checkpoints counted.
pub const MODEL_CLOCK_HZ: f64 = 10.0;

/// The rate of a source that states none (a video stream without one — FFmpeg's own default —
/// or a live source before its rate is measured): for frame times, periods and the annotated
/// video's rate.
pub const UNSTATED_SOURCE_RATE_HZ: f64 = 25.0;

/// A folder of images without `--fps`: one a second, as stills are shown.
pub const STILLS_RATE_HZ: f64 = 1.0;

/// Seconds from frame 0 to frame `index` at `rate_hz`.
pub fn seconds_at(index: f64, rate_hz: f64) -> f64 {
    index / rate_hz
}

/// The frames `seconds` span at `rate_hz` (fractional).
pub fn frames_in(seconds: f64, rate_hz: f64) -> f64 {
    seconds * rate_hz
}

/// Seconds between two frames at `rate_hz`.
pub fn period_s(rate_hz: f64) -> f64 {
    1.0 / rate_hz
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_and_seconds_convert_both_ways_at_any_rate() {
        assert_eq!(seconds_at(56.0, RELEASE_RATE_HZ), 2.0);
        assert_eq!(frames_in(1.5, MODEL_CLOCK_HZ), 15.0);
        assert_eq!(period_s(4.0), 0.25);
        // Exactly the division a frame's time was always computed by (numbers stay identical).
        for (i, rate) in [(7usize, 28.0f64), (123, 29.97), (1, 25.0)] {
            assert_eq!(seconds_at(i as f64, rate).to_bits(), (i as f64 / rate).to_bits());
        }
        let (lo, hi) = RELEASE_RATE_SPREAD_HZ;
        assert!(lo < RELEASE_RATE_HZ && RELEASE_RATE_HZ < hi);
    }
}
