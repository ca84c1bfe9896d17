//! PNG figures like the paper's: precision and recall vs the decision threshold, the median
//! intent probability aligned on intent onset, and confusion matrices.
//!
//! Text needs a TrueType font, loaded once at run time: `BECKON_FONT` or Debian's DejaVu Sans
//! (`fonts-dejavu-core`), so no fontconfig is needed.

use std::path::Path;
use std::sync::OnceLock;

use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

use crate::metrics::Confusion;
use crate::EvalError;

const DEFAULT_FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";
const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(127, 127, 127),
];

fn font() -> Result<(), EvalError> {
    static FONT: OnceLock<Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        let path = std::env::var("BECKON_FONT").unwrap_or_else(|_| DEFAULT_FONT.to_owned());
        let bytes = std::fs::read(&path).map_err(|e| format!("font {path}: {e} (install fonts-dejavu-core or set BECKON_FONT)"))?;
        // plotters keeps fonts for the life of the process.
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        register_font("sans-serif", FontStyle::Normal, bytes).map_err(|_| format!("font {path}: not a TrueType font"))
    })
    .clone()
    .map_err(|e| EvalError::Plot("font".into(), e))
}

fn plot_err(path: &Path) -> impl Fn(String) -> EvalError + '_ {
    move |e| EvalError::Plot(path.display().to_string(), e)
}

/// Draws into an RGB buffer, encodes it as PNG (image's encoder: plotters' own would bring a
/// second version of image and png into the build) and writes it atomically to `path`.
fn atomic_png(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend, plotters::coord::Shift>) -> Result<(), String>,
) -> Result<(), EvalError> {
    font()?;
    let err = plot_err(path);
    let mut rgb = vec![0u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        draw(&root).map_err(&err)?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    let image = image::RgbImage::from_raw(size.0, size.1, rgb).ok_or_else(|| err("short plot buffer".into()))?;
    beckon_core::atomic::write_atomic(path, |w| {
        let mut png = Vec::new();
        image.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).map_err(std::io::Error::other)?;
        w.write_all(&png)
    })
    .map_err(|e| err(e.to_string()))
}

type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>>;

/// A titled chart over `x` by `y` on `root`: the frame every figure here shares.
fn chart<'a, 'b>(
    root: &'a DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>,
    title: &str,
    title_size: u32,
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
) -> Result<Chart<'a, 'b>, String> {
    ChartBuilder::on(root)
        .caption(title, ("sans-serif", title_size))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(x, y)
        .map_err(|e| e.to_string())
}

/// The series' names in a white box at `position`: every figure's legend.
fn legend<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>, position: SeriesLabelPosition) -> Result<(), String> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(position)
        .draw()
        .map_err(|e| e.to_string())
}

/// A curve with a shaded band: `(x, mean, sd)` points.
pub type Band = Vec<(f64, f64, f64)>;

/// Precision and recall (mean over folds, shaded +- sd) against tau, one pair per configuration.
pub fn precision_recall(path: &Path, title: &str, curves: &[(String, Band, Band)]) -> Result<(), EvalError> {
    atomic_png(path, (960, 600), |root| {
        let mut chart = chart(root, title, 22, 0f64..1f64, 0f64..1.02f64)?;
        chart
            .configure_mesh()
            .x_desc("decision threshold tau")
            .y_desc("frame-level precision / recall")
            .draw()
            .map_err(|e| e.to_string())?;
        for (i, (name, precision, recall)) in curves.iter().enumerate() {
            let c = COLOURS[i % COLOURS.len()];
            for (band, dashed, what) in [(precision, false, "precision"), (recall, true, "recall")] {
                let mut poly: Vec<(f64, f64)> = band.iter().map(|&(x, m, s)| (x, (m + s).min(1.0))).collect();
                poly.extend(band.iter().rev().map(|&(x, m, s)| (x, (m - s).max(0.0))));
                chart.draw_series(std::iter::once(Polygon::new(poly, c.mix(0.15)))).map_err(|e| e.to_string())?;
                let style = if dashed { c.stroke_width(1) } else { c.stroke_width(2) };
                let pts: Vec<(f64, f64)> = band.iter().map(|&(x, m, _)| (x, m)).collect();
                chart
                    .draw_series(LineSeries::new(pts, style))
                    .map_err(|e| e.to_string())?
                    .label(format!("{name} {what}"))
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
            }
        }
        legend(&mut chart, SeriesLabelPosition::LowerLeft)?;
        Ok(())
    })
}

/// Median intent probability against frames since the intent onset (t = 0).
pub fn onset_aligned(path: &Path, title: &str, series: &[(String, Vec<(i64, f64)>)]) -> Result<(), EvalError> {
    let lo = series.iter().flat_map(|s| s.1.iter().map(|p| p.0)).min().unwrap_or(-30).min(-1) as f64;
    let hi = series.iter().flat_map(|s| s.1.iter().map(|p| p.0)).max().unwrap_or(30).max(1) as f64;
    atomic_png(path, (960, 600), |root| {
        let mut chart = chart(root, title, 22, lo..hi, 0f64..1.02f64)?;
        chart.configure_mesh().x_desc("frames since intent onset").y_desc("median p(intent)").draw().map_err(|e| e.to_string())?;
        chart.draw_series(LineSeries::new(vec![(0.0, 0.0), (0.0, 1.0)], BLACK.mix(0.5))).map_err(|e| e.to_string())?;
        for (i, (name, pts)) in series.iter().enumerate() {
            let c = COLOURS[i % COLOURS.len()];
            chart
                .draw_series(LineSeries::new(pts.iter().map(|&(t, p)| (t as f64, p)), c.stroke_width(2)))
                .map_err(|e| e.to_string())?
                .label(name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
        }
        legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
        Ok(())
    })
}

/// Lines against a shared x: `thick` series, then `thin` ones in the same colour order, on y in
/// [0, 1].
pub fn curves(
    path: &Path,
    title: &str,
    x_desc: &str,
    thick: &[(String, Vec<(f64, f64)>)],
    thin: &[(String, Vec<(f64, f64)>)],
) -> Result<(), EvalError> {
    let xs = || thick.iter().chain(thin).flat_map(|s| s.1.iter().map(|p| p.0));
    let (lo, hi) = (xs().fold(f64::INFINITY, f64::min), xs().fold(f64::NEG_INFINITY, f64::max));
    let (lo, hi) = if lo.is_finite() && hi > lo { (lo, hi) } else { (0.0, 1.0) };
    atomic_png(path, (960, 600), |root| {
        let mut chart = chart(root, title, 20, lo..hi, 0f64..1.02f64)?;
        chart.configure_mesh().x_desc(x_desc).draw().map_err(|e| e.to_string())?;
        for (set, width) in [(thick, 3), (thin, 1)] {
            for (i, (name, pts)) in set.iter().enumerate() {
                let c = COLOURS[i % COLOURS.len()];
                let pts: Vec<(f64, f64)> = pts.iter().copied().filter(|p| p.1.is_finite()).collect();
                chart
                    .draw_series(LineSeries::new(pts.clone(), c.stroke_width(width)))
                    .map_err(|e| e.to_string())?
                    .label(name.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(width)));
                chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 3, c.filled()))).map_err(|e| e.to_string())?;
            }
        }
        legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        Ok(())
    })
}

/// A reliability diagram: observed intent share against mean predicted probability per bin,
/// with the diagonal of perfect calibration; bins with no frames are left out.
pub fn reliability(path: &Path, title: &str, bins: &[crate::calibration::ReliabilityBin]) -> Result<(), EvalError> {
    atomic_png(path, (600, 600), |root| {
        let mut chart = chart(root, title, 18, 0f64..1f64, 0f64..1.02f64)?;
        chart
            .configure_mesh()
            .x_desc("mean predicted p(intent)")
            .y_desc("observed share of intent frames")
            .draw()
            .map_err(|e| e.to_string())?;
        chart.draw_series(LineSeries::new([(0.0, 0.0), (1.0, 1.0)], BLACK.mix(0.4).stroke_width(1))).map_err(|e| e.to_string())?;
        let pts: Vec<(f64, f64)> = bins.iter().filter(|b| b.count > 0).map(|b| (b.mean_predicted, b.observed)).collect();
        let c = COLOURS[0];
        chart.draw_series(LineSeries::new(pts.clone(), c.stroke_width(2))).map_err(|e| e.to_string())?;
        chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 4, c.filled()))).map_err(|e| e.to_string())?;
        Ok(())
    })
}

/// A 2 x 2 confusion matrix with counts and row shares.
pub fn confusion(path: &Path, title: &str, c: &Confusion) -> Result<(), EvalError> {
    atomic_png(path, (520, 520), |root| {
        let mut chart = chart(root, title, 18, 0f64..2f64, 0f64..2f64)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(3)
            .y_labels(3)
            .x_label_formatter(&|v| match v.round() as i64 {
                0 => "".into(),
                1 => "predicted".into(),
                _ => "".into(),
            })
            .y_label_formatter(&|v| match v.round() as i64 {
                1 => "actual".into(),
                _ => "".into(),
            })
            .draw()
            .map_err(|e| e.to_string())?;
        // Rows: actual intent (top), no intent (bottom). Columns: predicted no intent, intent.
        let cells = [
            (0, 1, c.fn_, c.tp + c.fn_, "FN"),
            (1, 1, c.tp, c.tp + c.fn_, "TP"),
            (0, 0, c.tn, c.tn + c.fp, "TN"),
            (1, 0, c.fp, c.tn + c.fp, "FP"),
        ];
        for (x, y, n, row, name) in cells {
            let share = if row == 0 { 0.0 } else { n as f64 / row as f64 };
            let shade = RGBColor(255 - (share * 200.0) as u8, 255 - (share * 140.0) as u8, 255);
            let (x, y) = (f64::from(x), f64::from(y));
            chart.draw_series(std::iter::once(Rectangle::new([(x, y), (x + 1.0, y + 1.0)], shade.filled()))).map_err(|e| e.to_string())?;
            chart
                .draw_series(std::iter::once(Text::new(format!("{name} {n}"), (x + 0.3, y + 0.6), ("sans-serif", 20))))
                .map_err(|e| e.to_string())?;
            chart
                .draw_series(std::iter::once(Text::new(format!("{:.1} % of row", 100.0 * share), (x + 0.25, y + 0.4), ("sans-serif", 15))))
                .map_err(|e| e.to_string())?;
        }
        let label = |s: &str, pos: (f64, f64)| Text::new(s.to_owned(), pos, ("sans-serif", 14));
        chart
            .draw_series([
                label("no intent", (0.35, -0.08)),
                label("intent", (1.4, -0.08)),
                label("intent", (-0.3, 1.5)),
                label("none", (-0.28, 0.5)),
            ])
            .map_err(|e| e.to_string())?;
        Ok(())
    })
}

/// Frame-level precision and recall bands over tau in 0..=1 (step 0.02), across splits.
pub fn pr_bands(splits: &[crate::SplitOutcome]) -> (Band, Band) {
    let mut precision = Vec::new();
    let mut recall = Vec::new();
    for i in 0..=50 {
        let tau = i as f32 / 50.0;
        let (mut ps, mut rs) = (Vec::new(), Vec::new());
        for s in splits {
            let c = Confusion::of(s.frame_scores.iter().map(|&(p, _)| p > tau), s.frame_scores.iter().map(|&(_, t)| t));
            ps.push(c.precision());
            rs.push(c.recall());
        }
        let band = |v: &[f64]| {
            let n = v.len().max(1) as f64;
            let m = v.iter().sum::<f64>() / n;
            (m, (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt())
        };
        let (pm, psd) = band(&ps);
        let (rm, rsd) = band(&rs);
        precision.push((f64::from(tau), pm, psd));
        recall.push((f64::from(tau), rm, rsd));
    }
    (precision, recall)
}

/// Median probability at each offset from intent onset in `-before..=after`, pooled over the
/// onset tracks of every split; offsets with no frame are left out.
pub fn onset_median(splits: &[crate::SplitOutcome], before: i64, after: i64) -> Vec<(i64, f64)> {
    (-before..=after)
        .filter_map(|t| {
            let mut v: Vec<f32> =
                splits.iter().flat_map(|s| &s.onset_curves).flat_map(|c| c.iter().filter(|p| p.0 == t).map(|p| p.1)).collect();
            if v.is_empty() {
                return None;
            }
            v.sort_by(f32::total_cmp);
            let n = v.len();
            let m = if n % 2 == 1 { f64::from(v[n / 2]) } else { (f64::from(v[n / 2 - 1]) + f64::from(v[n / 2])) / 2.0 };
            Some((t, m))
        })
        .collect()
}

/// One split's losses per epoch: its name, `(epoch, training loss)`, `(epoch, validation loss)`
/// (empty without validation sessions) and the epoch whose weights were kept.
pub type LossCurve = (String, Vec<(f64, f64)>, Vec<(f64, f64)>, usize);

/// Training (thin) and validation (thick) loss against the epoch, one colour per split, the kept
/// epoch ringed on the validation curve (on the training curve without one): where the model
/// began to fit its training windows and not the sessions it had not seen.
pub fn loss_curves(path: &Path, title: &str, curves: &[LossCurve]) -> Result<(), EvalError> {
    let pts = || curves.iter().flat_map(|c| c.1.iter().chain(&c.2)).filter(|p| p.1.is_finite());
    let x1 = pts().map(|p| p.0).fold(1.0f64, f64::max);
    let y1 = pts().map(|p| p.1).fold(0.0f64, f64::max).max(0.1) * 1.05;
    atomic_png(path, (960, 600), |root| {
        let mut chart = chart(root, title, 20, 0f64..x1 + 0.5, 0f64..y1)?;
        chart.configure_mesh().x_desc("epoch").y_desc("mean per-frame cross-entropy").draw().map_err(|e| e.to_string())?;
        for (i, (name, train, valid, kept)) in curves.iter().enumerate() {
            let c = COLOURS[i % COLOURS.len()];
            let finite = |v: &[(f64, f64)]| v.iter().copied().filter(|p| p.1.is_finite()).collect::<Vec<_>>();
            chart.draw_series(LineSeries::new(finite(train), c.stroke_width(1))).map_err(|e| e.to_string())?;
            chart
                .draw_series(LineSeries::new(finite(valid), c.stroke_width(3)))
                .map_err(|e| e.to_string())?
                .label(format!("{name} (thick: validation)"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3)));
            let on = if valid.is_empty() { train } else { valid };
            let ring = on.iter().find(|p| p.0 == *kept as f64 && p.1.is_finite());
            chart.draw_series(ring.map(|&p| Circle::new(p, 7, c.stroke_width(2)))).map_err(|e| e.to_string())?;
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        Ok(())
    })
}

/// MINT-RVAE's losses per epoch: the pose and emotion terms as trained, and with adversarial
/// training the critic's loss on drawn windows as the decoder sees it, the critic's own loss and
/// its accuracy (0.5: it cannot tell; 1: it always can).
pub fn rvae_losses(path: &Path, title: &str, history: &[beckon_models::RvaeEpoch]) -> Result<(), EvalError> {
    type Get = fn(&beckon_models::RvaeEpoch) -> f64;
    // The KL terms (of order 10, free bits included) are in the header's history, not here.
    let mut series: Vec<(&str, Get)> = vec![("pose", |e| e.pose), ("emotion", |e| e.emotion)];
    if history.iter().any(|e| e.critic > 0.0) {
        series.extend([
            ("adversarial (decoder)", (|e: &beckon_models::RvaeEpoch| e.adversarial) as Get),
            ("critic", |e| e.critic),
            ("critic accuracy", |e| e.critic_accuracy),
        ]);
    }
    let pts = |get: Get| history.iter().map(|e| (e.epoch as f64, get(e))).filter(|p| p.1.is_finite()).collect::<Vec<_>>();
    let y1 = series.iter().flat_map(|(_, g)| pts(*g)).map(|p| p.1).fold(0.0f64, f64::max).max(1.0) * 1.05;
    let x1 = history.len().max(1) as f64;
    atomic_png(path, (960, 600), |root| {
        let mut chart = chart(root, title, 20, 0f64..x1 + 0.5, 0f64..y1)?;
        chart.configure_mesh().x_desc("epoch").draw().map_err(|e| e.to_string())?;
        for (i, (name, get)) in series.iter().enumerate() {
            let c = COLOURS[i % COLOURS.len()];
            chart
                .draw_series(LineSeries::new(pts(*get), c.stroke_width(2)))
                .map_err(|e| e.to_string())?
                .label(*name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        Ok(())
    })
}

/// One split's lag-versus-false-engagement front (false engagements a minute, median lag in
/// seconds) and its chosen point.
pub type OperatingCurve = (String, Vec<(f64, f64)>, Option<(f64, f64)>);

/// The rules' fronts on each split's validation sessions, one line per split, the chosen rule a
/// larger ring (points whose interactions were mostly missed have no lag and are left out).
pub fn operating_curves(path: &Path, title: &str, curves: &[OperatingCurve]) -> Result<(), EvalError> {
    let pts = || curves.iter().flat_map(|c| c.1.iter().chain(c.2.iter()));
    let x1 = pts().map(|p| p.0).fold(0.0f64, f64::max).max(0.5) * 1.05;
    let y1 = pts().map(|p| p.1).fold(0.0f64, f64::max).max(1.0) * 1.05;
    atomic_png(path, (960, 600), |root| {
        let mut chart = chart(root, title, 20, 0f64..x1, 0f64..y1)?;
        chart
            .configure_mesh()
            .x_desc("false engagements a minute (validation sessions)")
            .y_desc("median lag after onset, s")
            .draw()
            .map_err(|e| e.to_string())?;
        for (i, (name, front, chosen)) in curves.iter().enumerate() {
            let c = COLOURS[i % COLOURS.len()];
            chart
                .draw_series(LineSeries::new(front.clone(), c.stroke_width(1)))
                .map_err(|e| e.to_string())?
                .label(name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
            chart.draw_series(front.iter().map(|&p| Circle::new(p, 2, c.filled()))).map_err(|e| e.to_string())?;
            chart.draw_series(chosen.iter().map(|&p| Circle::new(p, 7, c.stroke_width(2)))).map_err(|e| e.to_string())?;
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        Ok(())
    })
}

/// A 2-D scatter of labelled point sets (e.g. t-SNE of real vs synthetic windows).
pub fn scatter(path: &Path, title: &str, sets: &[(String, Vec<[f64; 2]>)]) -> Result<(), EvalError> {
    let all = || sets.iter().flat_map(|s| s.1.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for p in all() {
        x0 = x0.min(p[0]);
        x1 = x1.max(p[0]);
        y0 = y0.min(p[1]);
        y1 = y1.max(p[1]);
    }
    if !x0.is_finite() || x1 <= x0 || y1 <= y0 {
        (x0, x1, y0, y1) = (-1.0, 1.0, -1.0, 1.0);
    }
    let pad = |a: f64, b: f64| (b - a) * 0.05;
    let (px, py) = (pad(x0, x1), pad(y0, y1));
    atomic_png(path, (760, 700), |root| {
        let mut chart = chart(root, title, 20, x0 - px..x1 + px, y0 - py..y1 + py)?;
        chart.configure_mesh().disable_mesh().draw().map_err(|e| e.to_string())?;
        for (i, (name, pts)) in sets.iter().enumerate() {
            let c = COLOURS[i % COLOURS.len()];
            chart
                .draw_series(pts.iter().map(|p| Circle::new((p[0], p[1]), 3, c.mix(0.6).filled())))
                .map_err(|e| e.to_string())?
                .label(name.clone())
                .legend(move |(x, y)| Circle::new((x + 10, y), 4, c.filled()));
        }
        legend(&mut chart, SeriesLabelPosition::MiddleRight)?;
        Ok(())
    })
}
