//! Value parsers for numeric flags: a number that cannot mean anything (NaN, a negative rate, a
//! zero batch) is refused on the command line with clap's one-line usage error (exit 2), never
//! passed on to fail deep inside, or silently.

fn number<T: std::str::FromStr>(s: &str) -> Result<T, String>
where
    T::Err: std::fmt::Display,
{
    s.trim().parse::<T>().map_err(|e| format!("`{s}`: {e}"))
}

/// A DDS domain id as ROS 2 reads one (`--ros-domain-id` or `ROS_DOMAIN_ID`): 0-232, spaces
/// around it ignored.
pub fn ros_domain_id(value: &str) -> Result<u16, String> {
    let v = value.trim();
    v.parse::<u16>().ok().filter(|d| *d <= 232).ok_or_else(|| format!("`{v}` is not a ROS 2 domain id (0-232)"))
}

/// The domain a flag gives, else ROS_DOMAIN_ID (read only when ROS 2 is used; a bad value is a
/// usage error like the flag's; empty or unset is 0, as in ROS 2).
pub fn domain_from_env(flag: Option<u16>) -> anyhow::Result<u16> {
    Ok(match (flag, std::env::var("ROS_DOMAIN_ID")) {
        (Some(d), _) => d,
        (None, Ok(v)) if !v.trim().is_empty() => ros_domain_id(&v).map_err(|e| super::UsageError(format!("ROS_DOMAIN_ID: {e}")))?,
        (None, _) => 0,
    })
}

/// The cores this process may use (1 when unknown): the default worker threads.
pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
}

/// Slowest and fastest frame rates a flag may give, in frames per second: beyond them a frame's
/// time or period stops being a number a clock can hold.
pub const FRAME_RATE_RANGE: std::ops::RangeInclusive<f64> = 0.1..=1000.0;

/// A frame rate in [`FRAME_RATE_RANGE`].
pub fn frame_rate(s: &str) -> Result<f64, String> {
    let v: f64 = number(s)?;
    if FRAME_RATE_RANGE.contains(&v) {
        Ok(v)
    } else {
        Err(format!("{s} is not a frame rate in [{}, {}] frames per second", FRAME_RATE_RANGE.start(), FRAME_RATE_RANGE.end()))
    }
}

/// Most perception workers per core: each holds its own copy of the models (~80 MB at 640)
/// and more than two per core only queue for the same cores.
pub const WORKERS_PER_CORE: usize = 2;

/// A count of `what` from 1 to [`WORKERS_PER_CORE`] x the cores this process may use; `why`
/// ends the error.
fn per_core(s: &str, what: &str, why: &str) -> Result<usize, String> {
    let n = at_least(s, 1)?;
    let most = WORKERS_PER_CORE * cores();
    if n > most {
        return Err(format!("{n} {what} on {} cores: at most {most} ({why})", cores()));
    }
    Ok(n)
}

/// A worker count from 1 to [`WORKERS_PER_CORE`] x the cores this process may use.
pub fn workers(s: &str) -> Result<usize, String> {
    per_core(s, "workers", "each holds its own models, ~80 MB")
}

/// Threads from 1 to [`WORKERS_PER_CORE`] x the cores this process may use: more only contend
/// for the same cores, and each holds a stack and buffers of its own (`--threads 10000` held
/// 682 MB and never finished).
pub fn threads(s: &str) -> Result<usize, String> {
    per_core(s, "threads", "more only wait for the same cores")
}

/// `s` as a number in [0, 1] (`what` names it in the error).
fn unit<T: std::str::FromStr + PartialOrd + From<u8>>(s: &str, what: &str) -> Result<T, String>
where
    T::Err: std::fmt::Display,
{
    let v: T = number(s)?;
    if v >= T::from(0) && v <= T::from(1) {
        Ok(v)
    } else {
        Err(format!("{s} is not a {what} in [0, 1]"))
    }
}

/// A probability in [0, 1].
pub fn probability(s: &str) -> Result<f32, String> {
    unit(s, "probability")
}

/// A share in [0, 1] as f64.
pub fn share(s: &str) -> Result<f64, String> {
    unit(s, "share")
}

/// A share in [0, 1], or `natural` (`None`): as many as they are.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShareArg(pub Option<f64>);

impl std::fmt::Display for ShareArg {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0 {
            Some(v) => write!(f, "{v}"),
            None => f.write_str("natural"),
        }
    }
}

/// A [`ShareArg`].
pub fn share_or_natural(s: &str) -> Result<ShareArg, String> {
    if s == "natural" {
        return Ok(ShareArg(None));
    }
    share(s).map(|v| ShareArg(Some(v)))
}

/// A finite number above zero.
pub fn positive(s: &str) -> Result<f64, String> {
    let v: f64 = number(s)?;
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(format!("{s} must be a finite number above 0"))
    }
}

/// A finite number above zero, as an `f32`.
pub fn positive_f32(s: &str) -> Result<f32, String> {
    positive(s).and_then(|v| if v <= f64::from(f32::MAX) { Ok(v as f32) } else { Err(format!("{s} is too large")) })
}

/// A finite number of at least zero.
pub fn non_negative(s: &str) -> Result<f64, String> {
    let v: f64 = number(s)?;
    if v.is_finite() && v >= 0.0 {
        Ok(v)
    } else {
        Err(format!("{s} must be a finite number of at least 0"))
    }
}

/// A count of at least one.
pub fn at_least_one(s: &str) -> Result<usize, String> {
    at_least(s, 1)
}

/// At least two (folds).
pub fn at_least_two(s: &str) -> Result<usize, String> {
    at_least(s, 2)
}

fn at_least(s: &str, min: usize) -> Result<usize, String> {
    let v: usize = number(s)?;
    if v >= min {
        Ok(v)
    } else {
        Err(format!("must be at least {min}"))
    }
}

/// A time of the engagement rule: more than 0 and at most 60 seconds.
pub fn seconds(s: &str) -> Result<f32, String> {
    let v: f32 = number(s)?;
    if v > 0.0 && v <= 60.0 {
        Ok(v)
    } else {
        Err(format!("{v} is not a time in (0, 60] seconds"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn meaningless_numbers_are_refused() {
        for bad in ["nan", "inf", "2", "-5", "x"] {
            assert!(probability(bad).is_err(), "{bad}");
        }
        assert_eq!(probability("0.5"), Ok(0.5));
        for bad in ["nan", "0", "-1e-3", "inf"] {
            assert!(positive(bad).is_err(), "{bad}");
        }
        assert!(non_negative("0").is_ok() && non_negative("-0.1").is_err() && non_negative("NaN").is_err());
        assert!(at_least_one("0").is_err() && at_least_one("-1").is_err() && at_least_one("3") == Ok(3));
        assert!(threads("0").is_err() && threads("10000").is_err() && threads("1") == Ok(1));
        assert!(threads(&(WORKERS_PER_CORE * cores() + 1).to_string()).unwrap_err().contains("at most"));
        assert!(
            at_least_two("1").is_err()
                && seconds("0").is_err()
                && seconds("61").is_err()
                && seconds("NaN").is_err()
                && seconds("0.5") == Ok(0.5)
        );
        assert!(share("0.2") == Ok(0.2) && share("1.5").is_err());
        assert!(frame_rate("1e-20").is_err() && frame_rate("1e-308").is_err() && frame_rate("inf").is_err());
        assert!(frame_rate("30") == Ok(30.0) && frame_rate("1001").is_err());
        assert!(workers("1") == Ok(1) && workers(&(2 * cores()).to_string()).is_ok());
        assert!(workers(&(2 * cores() + 1).to_string()).unwrap_err().contains("at most"));
    }
}
