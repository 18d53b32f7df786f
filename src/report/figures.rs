//! The report's figures (PNG, plotters): per task, success and intervention rate over training
//! with a band over seeds (the paper's Fig. 2) beside the Kaplan-Meier share of runs at 90%,
//! and the critics' Bellman targets over training (its Fig. 4a).

use std::path::Path;

use plotters::prelude::*;

use super::runs::{Run, operator_share};
use super::stats::bootstrap_mean;
use super::survival::{kaplan_meier, short_at};
use crate::pact::Algo;
pub use crate::plot::FigureError;
use crate::plot::{
    Area, BandPoint, Series, clearest_corner, draw, drawing, legend, panel, y_range,
};

/// Points along each curve.
pub const CURVE_BINS: usize = 20;

/// One colour per algorithm, the same in every figure.
fn colour(algo: Algo) -> RGBColor {
    match algo {
        Algo::Pact => RGBColor(200, 60, 40),
        Algo::HilSerl => RGBColor(40, 90, 170),
        Algo::PactNoCorrection => RGBColor(230, 150, 30),
        Algo::PactNoPreference => RGBColor(60, 150, 70),
        Algo::HilSerlBc => RGBColor(130, 70, 160),
    }
}

/// An algorithm's curve, in its colour.
fn series(algo: Algo, points: Vec<BandPoint>) -> Series {
    Series { label: algo.name().to_string(), colour: colour(algo), points }
}

/// `value(run, bin start, bin end)` over `runs` in `bins` even bins of [0, x_max]: per bin, the
/// mean over the runs that have a value there with its 95% bootstrap interval (one run: the
/// run itself), at the bin's end. `pact report` and `pact plot` both draw these.
pub fn binned_band<R>(
    runs: &[R],
    bins: usize,
    x_max: u64,
    value: impl Fn(&R, u64, u64) -> Option<f64>,
) -> Vec<BandPoint> {
    let width = x_max.div_ceil(bins as u64).max(1);
    (1..=bins as u64)
        .filter_map(|i| {
            let (from, to) = ((i - 1) * width, i * width);
            let values: Vec<f64> = runs.iter().filter_map(|r| value(r, from, to)).collect();
            bootstrap_mean(&values).map(|e| BandPoint {
                x: to as f64,
                mean: e.mean,
                low: e.low,
                high: e.high,
            })
        })
        .collect()
}

/// [`binned_band`] of report runs at `CURVE_BINS` bins of [0, budget].
fn banded(
    runs: &[&Run],
    budget: u64,
    value: impl Fn(&Run, u64, u64) -> Option<f64>,
) -> Vec<BandPoint> {
    binned_band(runs, CURVE_BINS, budget, |r, from, to| value(r, from, to))
}

/// The operator's share of the steps of the episodes that ended in (from, to].
fn intervention_in(run: &Run, from: u64, to: u64) -> Option<f64> {
    operator_share(run.episodes.iter().filter(|e| e.env_steps > from && e.env_steps <= to))
}

/// The mean Bellman target of the updates logged in (from, to] (on detected segments when
/// `segments`).
fn target_in(run: &Run, from: u64, to: u64, segments: bool) -> Option<f64> {
    let values: Vec<f64> = run
        .targets
        .iter()
        .filter(|p| p.env_steps > from && p.env_steps <= to)
        .filter_map(|p| if segments { p.segment_target_q } else { Some(p.target_q_mean) })
        .collect();
    super::stats::mean(&values)
}

/// The Kaplan-Meier share of `runs` at >= 90% success by each of `CURVE_BINS` even points of
/// [0, budget], with its 95% interval (every run censored at exactly the budget).
fn reached_90_band(runs: &[&Run], budget: u64) -> Vec<BandPoint> {
    if runs.is_empty() {
        return Vec::new();
    }
    let curve = kaplan_meier(&runs.iter().map(|r| r.time_to_90(budget)).collect::<Vec<_>>());
    let width = budget.div_ceil(CURVE_BINS as u64).max(1);
    (1..=CURVE_BINS as u64)
        .map(|i| {
            let x = (i * width).min(budget);
            let s = short_at(&curve, x);
            BandPoint { x: x as f64, mean: 1.0 - s.short, low: 1.0 - s.high, high: 1.0 - s.low }
        })
        .collect()
}

/// `curves-<task>.png`: success (left), intervention rate (middle) and the share of runs at 90%
/// (right) over env steps.
pub fn learning_curves(
    path: &Path,
    task: &str,
    runs: &[Run],
    algos: &[Algo],
    budget: u64,
) -> Result<(), FigureError> {
    type Value = Box<dyn Fn(&Run, u64, u64) -> Option<f64>>;
    let panels: [(&str, &str, Value); 2] = [
        (
            "success rate (periodic evaluation on held-out seeds)",
            "success rate",
            Box::new(|r: &Run, _, to| Some(r.success_at(to))),
        ),
        (
            "intervention rate (operator steps / steps, per bin)",
            "intervention rate",
            Box::new(intervention_in),
        ),
    ];
    draw(
        path,
        (2100, 560),
        &format!("{task}: training dynamics, mean and 95% interval over seeds"),
        |root| {
            let areas = root.split_evenly((1, 3));
            for (area, (title, y_desc, value)) in areas.iter().zip(panels.iter()) {
                let series: Vec<Series> = algos
                    .iter()
                    .map(|&algo| {
                        series(
                            algo,
                            banded(
                                &runs.iter().filter(|r| r.algo == algo).collect::<Vec<_>>(),
                                budget,
                                value,
                            ),
                        )
                    })
                    .filter(|s| !s.points.is_empty())
                    .collect();
                // The legend where the curves are not (success may rise anywhere, or stay low).
                let legend = clearest_corner(&series, budget as f64, (0.0, 1.0));
                panel(area, title, y_desc, (budget as f64, (0.0, 1.0)), &series, legend)?;
            }
            let reached: Vec<Series> = algos
                .iter()
                .map(|&algo| {
                    let rs: Vec<&Run> = runs.iter().filter(|r| r.algo == algo).collect();
                    series(algo, reached_90_band(&rs, budget))
                })
                .filter(|s| !s.points.is_empty())
                .collect();
            let legend = clearest_corner(&reached, budget as f64, (0.0, 1.0));
            panel(
                &areas[2],
                "runs at >= 90% success (Kaplan-Meier, censored at the budget)",
                "share of runs",
                (budget as f64, (0.0, 1.0)),
                &reached,
                legend,
            )?;
            Ok(())
        },
    )
}

/// `target-q-<task>.png`: the critics' mean Bellman target over training, all rows (left) and
/// rows in detected segments (right), per algorithm.
pub fn target_q(
    path: &Path,
    task: &str,
    runs: &[Run],
    algos: &[Algo],
    budget: u64,
) -> Result<(), FigureError> {
    let series_of = |segments: bool| -> Vec<Series> {
        algos
            .iter()
            .map(|&algo| {
                let rs: Vec<&Run> = runs.iter().filter(|r| r.algo == algo).collect();
                series(algo, banded(&rs, budget, |r, from, to| target_in(r, from, to, segments)))
            })
            .filter(|s| !s.points.is_empty())
            .collect()
    };
    let (all, on_segments) = (series_of(false), series_of(true));
    draw(
        path,
        (1400, 560),
        &format!("{task}: critic Bellman targets over training, mean and 95% interval over seeds"),
        |root| {
            let areas = root.split_evenly((1, 2));
            let (x_max, y_all, y_segments) = (budget as f64, y_range(&all), y_range(&on_segments));
            panel(
                &areas[0],
                "mean target y over each batch",
                "target Q",
                (x_max, y_all),
                &all,
                clearest_corner(&all, x_max, y_all),
            )?;
            panel(
                &areas[1],
                "mean uncorrected target on detected-segment rows",
                "target Q",
                (x_max, y_segments),
                &on_segments,
                clearest_corner(&on_segments, x_max, y_segments),
            )
        },
    )
}

/// One intervention-containing successful training episode, as the case-study figure shows it.
pub struct CaseEpisode {
    pub algo: Algo,
    pub seed: u64,
    pub episode: u64,
    pub q: Vec<f64>,
    pub returns: Vec<f64>,
    pub intervening: Vec<bool>,
    /// Detected [t_a, t_r].
    pub segments: Vec<(usize, usize)>,
    /// TCP positions, base frame, metres.
    pub positions: Vec<[f64; 3]>,
    /// f_psi over the episode (state runs).
    pub progress: Option<Vec<f32>>,
}

/// Runs of consecutive true flags as [start, end) ranges.
fn runs_of(flags: &[bool]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = None;
    for (t, &f) in flags.iter().chain(std::iter::once(&false)).enumerate() {
        match (f, start) {
            (true, None) => start = Some(t),
            (false, Some(s)) => {
                out.push((s, t));
                start = None;
            }
            _ => {}
        }
    }
    out
}

const OPERATOR: RGBColor = RGBColor(70, 130, 180);
const SEGMENT: RGBColor = RGBColor(230, 120, 20);

/// `case-<task>.png`: the paper's appendix case study and its Fig. 3. Top: Q(s_t, a_t) against
/// the Monte Carlo return G_t over one episode per algorithm (HIL-SERL, PACT), the operator's
/// steps and the detected segments shaded. Bottom: PACT's episode as a TCP path in 3D with its
/// segments in orange and the operator's steps in blue, and its predicted progress.
pub fn case_study(path: &Path, task: &str, cases: &[CaseEpisode]) -> Result<(), FigureError> {
    draw(
        path,
        (1400, 1000),
        &format!(
            "{task}: case study, one successful training episode with takeovers per algorithm (late in each run)"
        ),
        |root| {
            let (top, bottom) = root.split_vertically(480);
            let top_areas = top.split_evenly((1, cases.len().max(1)));
            for (area, case) in top_areas.iter().zip(cases) {
                q_panel(area, case)?;
            }
            if let Some(case) = cases.iter().find(|c| c.algo == Algo::Pact).or(cases.first()) {
                let bottom_areas = bottom.split_evenly((1, 2));
                path_panel(&bottom_areas[0], case)?;
                if let Some(progress) = &case.progress {
                    progress_panel(&bottom_areas[1], case, progress)?;
                }
            }
            Ok(())
        },
    )
}

fn shade<DB: DrawingBackend>(
    case: &CaseEpisode,
    y: (f64, f64),
    chart: &mut ChartContext<
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
) -> Result<(), FigureError> {
    let span = |(a, b): (f64, f64), c: RGBColor| {
        Rectangle::new([(a - 0.5, y.0), (b - 0.5, y.1)], c.mix(0.22).filled())
    };
    chart
        .draw_series(
            runs_of(&case.intervening)
                .into_iter()
                .map(|(a, b)| span((a as f64, b as f64), OPERATOR)),
        )
        .map_err(drawing)?
        .label("operator in control")
        .legend(|(x, y)| Rectangle::new([(x, y - 6), (x + 16, y + 6)], OPERATOR.mix(0.4).filled()));
    chart
        .draw_series(case.segments.iter().map(|&(a, r)| span((a as f64, r as f64 + 1.0), SEGMENT)))
        .map_err(drawing)?
        .label("detected segment [t_a, t_r]")
        .legend(|(x, y)| Rectangle::new([(x, y - 6), (x + 16, y + 6)], SEGMENT.mix(0.5).filled()));
    Ok(())
}

fn q_panel(area: &Area, case: &CaseEpisode) -> Result<(), FigureError> {
    let values = case.q.iter().chain(&case.returns);
    let (lo, hi) =
        values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(*v), b.max(*v)));
    let pad = 0.05 * (hi - lo).max(1e-3);
    let y = (lo.min(0.0) - pad, hi + pad);
    let mut chart = ChartBuilder::on(area)
        .caption(
            format!(
                "{} (seed {}, episode {}): Q against the MC return",
                case.algo, case.seed, case.episode
            ),
            ("sans-serif", 17),
        )
        .margin(14)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(-0.5f64..case.q.len().max(2) as f64 - 0.5, y.0..y.1)
        .map_err(drawing)?;
    chart
        .configure_mesh()
        .x_desc("step t")
        .y_desc("value")
        .x_label_formatter(&|x| format!("{x:.0}"))
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(drawing)?;
    shade(case, y, &mut chart)?;
    let q_colour = colour(case.algo);
    chart
        .draw_series(LineSeries::new(
            case.q.iter().enumerate().map(|(t, v)| (t as f64, *v)),
            q_colour.stroke_width(2),
        ))
        .map_err(drawing)?
        .label("Q(s_t, a_t), critic ensemble mean")
        .legend(move |(x, y)| {
            PathElement::new(vec![(x, y), (x + 16, y)], q_colour.stroke_width(2))
        });
    chart
        .draw_series(LineSeries::new(
            case.returns.iter().enumerate().map(|(t, v)| (t as f64, *v)),
            BLACK.stroke_width(2),
        ))
        .map_err(drawing)?
        .label("Monte Carlo return G_t")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK.stroke_width(2)));
    // G_t rises to its end at the upper right and Q follows it: the lower right is free.
    legend(&mut chart, SeriesLabelPosition::LowerRight)
}

fn path_panel(area: &Area, case: &CaseEpisode) -> Result<(), FigureError> {
    let range = |axis: usize| {
        let (lo, hi) = case
            .positions
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p[axis]), b.max(p[axis])));
        let pad = 0.05 * (hi - lo).max(1e-3);
        (lo - pad)..(hi + pad)
    };
    let mut chart = ChartBuilder::on(area)
        .caption(
            format!(
                "{} episode {}: TCP path, base frame, m (x across, z up, y into the page)",
                case.algo, case.episode
            ),
            ("sans-serif", 17),
        )
        .margin(14)
        .build_cartesian_3d(range(0), range(2), range(1))
        .map_err(drawing)?;
    chart.with_projection(|mut p| {
        p.yaw = 0.6;
        p.pitch = 0.35;
        p.scale = 0.85;
        p.into_matrix()
    });
    chart.configure_axes().label_style(("sans-serif", 12)).draw().map_err(drawing)?;
    let point = |t: usize| {
        let p = case.positions[t];
        (p[0], p[2], p[1])
    };
    let in_segment = |t: usize| case.segments.iter().any(|&(a, r)| (a..=r).contains(&t));
    let colour_of = |t: usize| {
        if case.intervening[t] {
            OPERATOR
        } else if in_segment(t) {
            SEGMENT
        } else {
            RGBColor(120, 120, 120)
        }
    };
    for t in 1..case.positions.len() {
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![point(t - 1), point(t)],
                colour_of(t - 1).stroke_width(3),
            )))
            .map_err(drawing)?;
    }
    let labels = [
        ("policy", RGBColor(120, 120, 120)),
        ("detected segment", SEGMENT),
        ("operator", OPERATOR),
    ];
    for (label, c) in labels {
        chart
            .draw_series(std::iter::empty::<PathElement<(f64, f64, f64)>>())
            .map_err(drawing)?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(3)));
    }
    legend(&mut chart, SeriesLabelPosition::UpperRight)
}

fn progress_panel(area: &Area, case: &CaseEpisode, progress: &[f32]) -> Result<(), FigureError> {
    let y = (0.0, 1.05);
    let mut chart = ChartBuilder::on(area)
        .caption(
            format!("{} episode {}: predicted progress f_psi", case.algo, case.episode),
            ("sans-serif", 17),
        )
        .margin(14)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(-0.5f64..progress.len().max(2) as f64 - 0.5, y.0..y.1)
        .map_err(drawing)?;
    chart
        .configure_mesh()
        .x_desc("step t")
        .y_desc("progress")
        .x_label_formatter(&|x| format!("{x:.0}"))
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(drawing)?;
    shade(case, y, &mut chart)?;
    chart
        .draw_series(LineSeries::new(
            progress.iter().enumerate().map(|(t, p)| (t as f64, f64::from(*p))),
            BLACK.stroke_width(2),
        ))
        .map_err(drawing)?
        .label("f_psi(o_t)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK.stroke_width(2)));
    legend(&mut chart, SeriesLabelPosition::UpperLeft)
}
