//! Drawing PNG figures with plotters: the embedded font, a titled canvas, and a chart of
//! curves over env steps with a shaded band each. Shared by `pact report` and `pact plot`.

use std::path::Path;

use plotters::prelude::*;

/// DejaVu Sans (assets/fonts, with its licence): plot text without depending on system fonts.
const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

#[derive(Debug, thiserror::Error)]
#[error("cannot draw {path}: {detail}")]
pub struct FigureError {
    path: String,
    detail: String,
}

/// One point of a curve: at `x`, the mean and the band [low, high] around it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BandPoint {
    pub x: f64,
    pub mean: f64,
    pub low: f64,
    pub high: f64,
}

/// A labelled curve with its band.
#[derive(Debug, Clone)]
pub struct Series {
    pub label: String,
    pub colour: RGBColor,
    pub points: Vec<BandPoint>,
}

pub type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

/// A drawing error inside a figure; [`draw`] names the file it was drawing.
pub fn drawing(e: impl std::fmt::Display) -> FigureError {
    FigureError { path: String::new(), detail: e.to_string() }
}

/// A `size` PNG at `path` with `caption` on top; `body` draws the rest.
pub fn draw(
    path: &Path,
    size: (u32, u32),
    caption: &str,
    body: impl FnOnce(&Area) -> Result<(), FigureError>,
) -> Result<(), FigureError> {
    let error = |detail: String| FigureError { path: path.display().to_string(), detail };
    plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
        .map_err(|_| error("the embedded font is invalid".into()))?;
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| error(e.to_string()))?;
    let (title, rest) = root.split_vertically(40);
    title.titled(caption, ("sans-serif", 22)).map_err(|e| error(e.to_string()))?;
    body(&rest).map_err(|e| FigureError { path: path.display().to_string(), detail: e.detail })?;
    root.present().map_err(|e| error(e.to_string()))
}

/// Writes `text` onto an RGB image (`width` x `height`, interleaved) at its top-left corner, in
/// white on a dark shadow so it reads on any scene, its height an eighth of the image's (at
/// least 11 px).
pub fn caption_rgb(rgb: &mut [u8], width: u32, height: u32, text: &str) -> Result<(), String> {
    plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
        .map_err(|_| "the embedded font is invalid".to_string())?;
    let size = (f64::from(height) * 0.12).max(11.0);
    let root = BitMapBackend::with_buffer(rgb, (width, height)).into_drawing_area();
    for (colour, offset) in [(&BLACK, 1), (&WHITE, 0)] {
        let style = ("sans-serif", size).into_font().color(colour);
        root.draw_text(text, &style, (3 + offset, 2 + offset)).map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())
}

/// The series' legend in a framed, half-transparent box at `position`.
pub fn legend<'a, 'b: 'a, CT>(
    chart: &mut ChartContext<'a, BitMapBackend<'b>, CT>,
    position: SeriesLabelPosition,
) -> Result<(), FigureError>
where
    CT: plotters::coord::CoordTranslate,
{
    chart
        .configure_series_labels()
        .position(position)
        .label_font(("sans-serif", 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(drawing)
}

/// The y range that holds every band of `series`, padded by 5%; (0, 1) without any point.
pub fn y_range(series: &[Series]) -> (f64, f64) {
    let values = series.iter().flat_map(|s| s.points.iter().flat_map(|q| [q.low, q.high]));
    let (lo, hi) =
        values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if !lo.is_finite() || !hi.is_finite() {
        return (0.0, 1.0);
    }
    let pad = 0.05 * (hi - lo).max(1e-3);
    (lo - pad, hi + pad)
}

/// The legend's corner that the curves and bands cross least: each corner's box (the outer 35%
/// of the width, 30% of the height) counts the points whose band overlaps it. Ties go to the
/// upper right, then lower right, upper left, lower left.
pub fn clearest_corner(
    series: &[Series],
    x_max: f64,
    (y_low, y_high): (f64, f64),
) -> SeriesLabelPosition {
    let (box_w, box_h) = (0.35 * x_max, 0.30 * (y_high - y_low));
    let corners = [
        (SeriesLabelPosition::UpperRight, true, true),
        (SeriesLabelPosition::LowerRight, true, false),
        (SeriesLabelPosition::UpperLeft, false, true),
        (SeriesLabelPosition::LowerLeft, false, false),
    ];
    let crossings = |right: bool, upper: bool| {
        let in_x = |x: f64| if right { x >= x_max - box_w } else { x <= box_w };
        let (from, to) = if upper { (y_high - box_h, y_high) } else { (y_low, y_low + box_h) };
        series
            .iter()
            .flat_map(|s| &s.points)
            .filter(|p| in_x(p.x) && p.high >= from && p.low <= to)
            .count()
    };
    corners
        .into_iter()
        .min_by_key(|&(_, right, upper)| crossings(right, upper))
        .map(|(at, _, _)| at)
        .expect("four corners")
}

/// Decimals that tell the y ticks of `(low, high)` apart: about ten ticks, so a tick step near a
/// tenth of the span, each shown to its first significant digit (0 to 6 decimals).
pub fn tick_decimals((low, high): (f64, f64)) -> usize {
    let step = (high - low).abs() / 10.0;
    if !(step.is_finite() && step > 0.0) {
        return 2;
    }
    (-step.log10()).ceil().clamp(0.0, 6.0) as usize
}

/// Pixels for a y axis's tick labels of `(low, high)` at `decimals` and its description beside
/// them, at 14-pixel labels: about 8 pixels a character, 26 for the description and a gap.
fn y_label_area_px((low, high): (f64, f64), decimals: usize) -> u32 {
    let widest = [low, high].iter().map(|v| format!("{v:.decimals$}").len()).max().unwrap_or(4);
    (widest as u32 * 8 + 26).max(56)
}

/// One chart over env steps in [0, `x_max`] and `y`: a line and a band per series.
pub fn panel(
    area: &Area,
    title: &str,
    y_desc: &str,
    (x_max, y): (f64, (f64, f64)),
    series: &[Series],
    legend_at: SeriesLabelPosition,
) -> Result<(), FigureError> {
    // Tick labels as precise as the span needs, and room for them beside the description.
    let decimals = tick_decimals(y);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 17))
        .margin(14)
        .x_label_area_size(40)
        .y_label_area_size(y_label_area_px(y, decimals))
        .build_cartesian_2d(0f64..x_max.max(1.0), y.0..y.1)
        .map_err(drawing)?;
    chart
        .configure_mesh()
        .x_desc("env steps")
        .y_desc(y_desc)
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_label_formatter(&|v| format!("{v:.decimals$}"))
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(drawing)?;
    for s in series {
        let c = s.colour;
        let band: Vec<(f64, f64)> = s
            .points
            .iter()
            .map(|p| (p.x, p.high))
            .chain(s.points.iter().rev().map(|p| (p.x, p.low)))
            .collect();
        chart
            .draw_series(std::iter::once(Polygon::new(band, c.mix(0.18).filled())))
            .map_err(drawing)?;
        chart
            .draw_series(LineSeries::new(s.points.iter().map(|p| (p.x, p.mean)), c.stroke_width(2)))
            .map_err(drawing)?
            .label(s.label.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(3)));
    }
    // A chart with nothing drawn has nothing to name (an empty box otherwise).
    if series.iter().all(|s| s.points.is_empty()) {
        return Ok(());
    }
    legend(&mut chart, legend_at)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(points: &[(f64, f64)]) -> Series {
        Series {
            label: "s".into(),
            colour: BLACK,
            points: points
                .iter()
                .map(|&(x, y)| BandPoint { x, mean: y, low: y - 0.05, high: y + 0.05 })
                .collect(),
        }
    }

    #[test]
    fn y_ticks_get_the_decimals_that_tell_them_apart() {
        // (span, decimals): ticks a tenth of the span apart, to their first significant digit.
        assert_eq!(tick_decimals((0.0, 1.0)), 1);
        assert_eq!(tick_decimals((0.0, 100.0)), 0);
        assert_eq!(tick_decimals((-0.19210, -0.19202)), 6, "a span of 8e-5: steps of 8e-6");
        assert_eq!(tick_decimals((2.66978, 2.66987)), 6);
        assert_eq!(tick_decimals((0.0098, 0.0099)), 5);
        assert_eq!(tick_decimals((1.0, 1.0)), 2, "no span");
        // Adjacent ticks a tenth of the span apart print differently.
        let (low, high) = (-0.12537, -0.12528);
        let d = tick_decimals((low, high));
        let step = (high - low) / 10.0;
        assert_ne!(format!("{low:.d$}"), format!("{:.d$}", low + step));
        // The label area grows with the widest label: "-0.192100" is 9 characters.
        assert_eq!(y_label_area_px((-0.19210, -0.19202), 6), 9 * 8 + 26);
        assert_eq!(y_label_area_px((0.0, 1.0), 1), 56);
    }

    #[test]
    fn the_legend_goes_to_the_corner_the_curves_leave_free() {
        let corner = |points: &[(f64, f64)]| clearest_corner(&[series(points)], 100.0, (0.0, 1.0));
        // Success that stays low and rises a little at the end: not the lower right.
        let low_then_rising = [(0.0, 0.0), (50.0, 0.0), (80.0, 0.05), (100.0, 0.15)];
        assert!(matches!(corner(&low_then_rising), SeriesLabelPosition::UpperRight));
        // A curve that climbs to the upper right: the lower right is free.
        let climbing = [(0.0, 0.0), (30.0, 0.2), (70.0, 0.9), (100.0, 1.0)];
        assert!(matches!(corner(&climbing), SeriesLabelPosition::LowerRight));
        // High on the right and low on the left: the upper left.
        let crossing =
            [(0.0, 0.1), (20.0, 0.1), (70.0, 0.2), (80.0, 0.5), (100.0, 0.95), (90.0, 0.05)];
        assert!(matches!(corner(&crossing), SeriesLabelPosition::UpperLeft));
    }
}
