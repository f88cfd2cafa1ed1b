//! SVG figures drawn with `plotters`: maps (north up, east right, equal scale on both axes) and
//! line charts, each with labelled axes and a legend in a panel of its own beside the plot, so
//! that it never covers data. `rcaapf fly` (map.svg, rss.svg) and `rcaapf report` draw with these
//! two functions only.
//!
//! Text is SVG text (no font files are read); its width is estimated for the layout only.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::plan::{Obstacle, V2};

/// A colour as (red, green, blue).
pub type Rgb = (u8, u8, u8);

/// The colours of the figures (colour-blind-safe order of the Tableau 10 palette).
pub mod colors {
    use super::Rgb;
    pub const BLUE: Rgb = (31, 119, 180);
    pub const ORANGE: Rgb = (255, 127, 14);
    pub const GREEN: Rgb = (44, 160, 44);
    pub const RED: Rgb = (214, 39, 40);
    pub const PURPLE: Rgb = (148, 103, 189);
    pub const BROWN: Rgb = (140, 86, 75);
    pub const PINK: Rgb = (227, 119, 194);
    pub const GREY: Rgb = (127, 127, 127);
    pub const OLIVE: Rgb = (188, 189, 34);
    pub const CYAN: Rgb = (23, 190, 207);
    pub const BLACK: Rgb = (0, 0, 0);
    /// Obstacle fill.
    pub const OBSTACLE: Rgb = (170, 170, 170);
    /// Series colours in order.
    pub const CYCLE: [Rgb; 10] = [
        BLUE, ORANGE, GREEN, RED, PURPLE, BROWN, PINK, CYAN, OLIVE, GREY,
    ];
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stroke {
    Solid,
    Dashed,
    /// Unconnected dots (a scatter).
    Dots,
    /// A line with a dot on every point.
    SolidWithDots,
}

/// One line or scatter of a chart, points as (x, y) in the chart's units.
#[derive(Debug, Clone)]
pub struct Series {
    pub label: String,
    pub color: Rgb,
    pub stroke: Stroke,
    pub points: Vec<(f64, f64)>,
}

/// One line or scatter of a map, points as (north, east) metres.
#[derive(Debug, Clone)]
pub struct MapLayer {
    pub label: String,
    pub color: Rgb,
    pub stroke: Stroke,
    pub points_ne_m: Vec<V2>,
}

/// What a map marker stands for; each kind has its own shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MarkerKind {
    /// Green disc.
    Start,
    /// Gold star.
    Goal,
    /// Red cross.
    FaultOnset,
    /// Orange diamond.
    Detection,
    /// Black triangle.
    Collision,
}

/// A point of interest on a map.
#[derive(Debug, Clone)]
pub struct Marker {
    pub kind: MarkerKind,
    /// The legend's text.
    pub label: String,
    pub pos_ne_m: V2,
}

/// A map: obstacles (filled, their inflated outline dashed when `inflation_m > 0`), GBS sites
/// with their names written beside them, lines, scatters and markers.
#[derive(Debug, Clone, Default)]
pub struct MapFigure {
    pub title: String,
    pub obstacles: Vec<Obstacle>,
    /// Drawn as a dashed outline around every obstacle (m); 0 for none.
    pub inflation_m: f64,
    /// (name, position NE m) of each GBS.
    pub gbs: Vec<(String, V2)>,
    pub layers: Vec<MapLayer>,
    pub markers: Vec<Marker>,
    /// The part of the plane to show, (south-west, north-east) corners NE m; `None`: everything
    /// but the scatters, with a margin. Scatter points outside it are left out.
    pub view_ne_m: Option<(V2, V2)>,
}

/// A vertical line across a chart (an event in time).
#[derive(Debug, Clone)]
pub struct VLine {
    pub label: String,
    pub x: f64,
    pub color: Rgb,
}

/// A line chart.
#[derive(Debug, Clone, Default)]
pub struct LineChart {
    pub title: String,
    /// Axis descriptions, with the unit in parentheses: "time (s)".
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    pub vlines: Vec<VLine>,
    /// Axis ranges; `None`: the data's, with a margin.
    pub x_range: Option<(f64, f64)>,
    pub y_range: Option<(f64, f64)>,
    /// Decimals of the tick labels.
    pub x_decimals: usize,
    pub y_decimals: usize,
    /// `Some(floor)`: a logarithmic x axis (values below `floor` are drawn at it).
    pub x_log_floor: Option<f64>,
}

/// A figure that could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The SVG backend refused an element (it writes into a string, so this is a plotters
    /// layout or drawing error, not I/O).
    #[error("cannot draw the figure: {0}")]
    Backend(#[from] DrawingAreaErrorKind<std::io::Error>),
}

fn err(e: DrawingAreaErrorKind<std::io::Error>) -> PlotError {
    PlotError::Backend(e)
}

fn rgb(c: Rgb) -> RGBColor {
    RGBColor(c.0, c.1, c.2)
}

const FONT: &str = "sans-serif";
const TITLE_H: u32 = 40;
const LEGEND_W: u32 = 250;
const LEGEND_ROW: i32 = 24;
const MARGIN: u32 = 14;
const X_LABEL_H: u32 = 52;
const Y_LABEL_W: u32 = 72;

/// What a legend row shows before its text.
#[derive(Debug, Clone, Copy)]
enum Glyph {
    Line(Rgb, Stroke),
    Marker(MarkerKind),
    Fill(Rgb),
    Gbs,
}

fn text_style(size: f64, h: HPos, v: VPos) -> TextStyle<'static> {
    TextStyle::from((FONT, size).into_font()).pos(Pos::new(h, v))
}

fn draw_title(area: &DrawingArea<SVGBackend, Shift>, title: &str) -> Result<(), PlotError> {
    let (w, _) = area.dim_in_pixel();
    area.draw(&Text::new(
        title.to_string(),
        (w as i32 / 2, TITLE_H as i32 / 2),
        text_style(22.0, HPos::Center, VPos::Center),
    ))
    .map_err(err)
}

/// Draws a marker centred on the pixel `c`.
fn draw_marker(
    area: &DrawingArea<SVGBackend, Shift>,
    kind: MarkerKind,
    c: (i32, i32),
) -> Result<(), PlotError> {
    let (x, y) = c;
    let outline = ShapeStyle::from(&BLACK).stroke_width(1);
    match kind {
        MarkerKind::Start => {
            area.draw(&Circle::new(c, 7, rgb(colors::GREEN).filled()))
                .map_err(err)?;
            area.draw(&Circle::new(c, 7, outline)).map_err(err)?;
        }
        MarkerKind::Goal => {
            let pts: Vec<(i32, i32)> = (0..10)
                .map(|k| {
                    let r = if k % 2 == 0 { 10.0 } else { 4.2 };
                    let a = std::f64::consts::PI * (k as f64 / 5.0 - 0.5);
                    (
                        x + (r * a.cos()).round() as i32,
                        y + (r * a.sin()).round() as i32,
                    )
                })
                .collect();
            area.draw(&Polygon::new(pts.clone(), RGBColor(240, 190, 0).filled()))
                .map_err(err)?;
            let mut closed = pts;
            closed.push(closed[0]);
            area.draw(&PathElement::new(closed, outline)).map_err(err)?;
        }
        MarkerKind::FaultOnset => {
            let s = ShapeStyle::from(&rgb(colors::RED)).stroke_width(3);
            area.draw(&PathElement::new(vec![(x - 7, y - 7), (x + 7, y + 7)], s))
                .map_err(err)?;
            area.draw(&PathElement::new(vec![(x - 7, y + 7), (x + 7, y - 7)], s))
                .map_err(err)?;
        }
        MarkerKind::Detection => {
            let pts = vec![(x, y - 8), (x + 8, y), (x, y + 8), (x - 8, y)];
            area.draw(&Polygon::new(pts.clone(), rgb(colors::ORANGE).filled()))
                .map_err(err)?;
            let mut closed = pts;
            closed.push(closed[0]);
            area.draw(&PathElement::new(closed, outline)).map_err(err)?;
        }
        MarkerKind::Collision => {
            let pts = vec![(x, y - 8), (x + 8, y + 6), (x - 8, y + 6)];
            area.draw(&Polygon::new(pts, BLACK.filled())).map_err(err)?;
        }
    }
    Ok(())
}

fn draw_gbs_square(area: &DrawingArea<SVGBackend, Shift>, c: (i32, i32)) -> Result<(), PlotError> {
    let (x, y) = c;
    area.draw(&Rectangle::new(
        [(x - 6, y - 6), (x + 6, y + 6)],
        rgb(colors::PURPLE).filled(),
    ))
    .map_err(err)
}

/// The legend, one row per entry, in its own panel.
fn draw_legend(
    area: &DrawingArea<SVGBackend, Shift>,
    entries: &[(String, Glyph)],
) -> Result<(), PlotError> {
    let (x0, mut y) = (8, 20);
    for (label, glyph) in entries {
        let mid = (x0 + 16, y);
        match *glyph {
            Glyph::Line(c, stroke) => {
                let s = ShapeStyle::from(&rgb(c)).stroke_width(2);
                match stroke {
                    Stroke::Solid => area
                        .draw(&PathElement::new(vec![(x0, y), (x0 + 32, y)], s))
                        .map_err(err)?,
                    Stroke::Dashed => {
                        for k in 0..3 {
                            let a = x0 + 12 * k;
                            area.draw(&PathElement::new(vec![(a, y), (a + 7, y)], s))
                                .map_err(err)?;
                        }
                    }
                    Stroke::Dots => {
                        for k in 0..3 {
                            area.draw(&Circle::new((x0 + 4 + 12 * k, y), 2, rgb(c).filled()))
                                .map_err(err)?;
                        }
                    }
                    Stroke::SolidWithDots => {
                        area.draw(&PathElement::new(vec![(x0, y), (x0 + 32, y)], s))
                            .map_err(err)?;
                        area.draw(&Circle::new(mid, 3, rgb(c).filled()))
                            .map_err(err)?;
                    }
                }
            }
            Glyph::Marker(kind) => draw_marker(area, kind, mid)?,
            Glyph::Fill(c) => area
                .draw(&Rectangle::new(
                    [(x0 + 6, y - 7), (x0 + 26, y + 7)],
                    rgb(c).filled(),
                ))
                .map_err(err)?,
            Glyph::Gbs => draw_gbs_square(area, mid)?,
        }
        area.draw(&Text::new(
            label.clone(),
            (x0 + 42, y),
            text_style(15.0, HPos::Left, VPos::Center),
        ))
        .map_err(err)?;
        y += LEGEND_ROW;
    }
    Ok(())
}

/// Width of the legend panel: the glyph, then the longest label at about 8.6 px per character
/// of 15 px text (an estimate: SVG text is measured by the viewer), at least `LEGEND_W`.
fn legend_width(entries: &[(String, Glyph)]) -> u32 {
    let chars = entries
        .iter()
        .map(|e| e.0.chars().count())
        .max()
        .unwrap_or(0);
    LEGEND_W.max(42 + 8 + (chars as f64 * 8.6).ceil() as u32 + 16)
}

fn legend_height(rows: usize) -> u32 {
    (20 + LEGEND_ROW * rows as i32 + 10) as u32
}

/// Points of a circle as a closed polygon (NE m), `n` vertices.
fn circle_ne(c: V2, r: f64, n: usize) -> Vec<V2> {
    (0..n)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / n as f64;
            V2::new(c.x + r * a.cos(), c.y + r * a.sin())
        })
        .collect()
}

/// The outline of `o` grown by `d` m (a circle's exactly; a polygon's vertices pushed out along
/// their bisectors, enough for a picture).
fn outline_ne(o: &Obstacle, d: f64) -> Vec<V2> {
    match o {
        Obstacle::Circle {
            center_ne_m,
            radius_m,
        } => circle_ne(*center_ne_m, radius_m + d, 64),
        Obstacle::Polygon { vertices_ne_m } => {
            if d <= 0.0 {
                return vertices_ne_m.clone();
            }
            let n = vertices_ne_m.len();
            let c = vertices_ne_m.iter().fold(V2::zeros(), |a, v| a + v) / n.max(1) as f64;
            vertices_ne_m
                .iter()
                .map(|v| {
                    let out = v - c;
                    let len = out.norm();
                    if len > 0.0 {
                        v + out * (d / len)
                    } else {
                        *v
                    }
                })
                .collect()
        }
    }
}

/// Liang-Barsky: the part of the segment a-b inside the box, if any.
fn clip_segment(a: V2, b: V2, lo: V2, hi: V2) -> Option<(V2, V2)> {
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    let d = b - a;
    for (p, q) in [
        (-d.x, a.x - lo.x),
        (d.x, hi.x - a.x),
        (-d.y, a.y - lo.y),
        (d.y, hi.y - a.y),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
            if t0 > t1 {
                return None;
            }
        }
    }
    Some((a + d * t0, a + d * t1))
}

/// A polyline cut to the box: the runs of it that lie inside.
fn clip_polyline(points: &[V2], lo: V2, hi: V2) -> Vec<Vec<V2>> {
    let mut runs: Vec<Vec<V2>> = Vec::new();
    let mut cur: Vec<V2> = Vec::new();
    for w in points.windows(2) {
        match clip_segment(w[0], w[1], lo, hi) {
            Some((p, q)) => {
                if cur.last().is_none_or(|l| (l - p).norm() > 1e-9) {
                    if cur.len() >= 2 {
                        runs.push(std::mem::take(&mut cur));
                    }
                    cur.clear();
                    cur.push(p);
                }
                cur.push(q);
            }
            None => {
                if cur.len() >= 2 {
                    runs.push(std::mem::take(&mut cur));
                }
                cur.clear();
            }
        }
    }
    if cur.len() >= 2 {
        runs.push(cur);
    }
    runs
}

/// The view of a map: everything but scatters, grown by 8 % of its size (at least 15 m), so that
/// markers and GBS names stay inside.
fn map_view(fig: &MapFigure) -> (V2, V2) {
    if let Some(v) = fig.view_ne_m {
        return v;
    }
    let mut pts: Vec<V2> = Vec::new();
    for o in &fig.obstacles {
        pts.extend(outline_ne(o, fig.inflation_m.max(0.0)));
    }
    pts.extend(fig.gbs.iter().map(|g| g.1));
    for l in &fig.layers {
        if l.stroke != Stroke::Dots {
            pts.extend(l.points_ne_m.iter().copied());
        }
    }
    pts.extend(fig.markers.iter().map(|m| m.pos_ne_m));
    let pts: Vec<V2> = pts
        .into_iter()
        .filter(|p| p.x.is_finite() && p.y.is_finite())
        .collect();
    let Some(first) = pts.first().copied() else {
        return (V2::new(-50.0, -50.0), V2::new(50.0, 50.0));
    };
    let (mut lo, mut hi) = pts
        .iter()
        .fold((first, first), |(lo, hi), p| (lo.inf(p), hi.sup(p)));
    let pad = ((hi - lo).max() * 0.08).max(15.0);
    lo -= V2::repeat(pad);
    hi += V2::repeat(pad);
    (lo, hi)
}

fn decimals_for(span: f64) -> usize {
    if span >= 20.0 {
        0
    } else if span >= 2.0 {
        1
    } else {
        2
    }
}

/// Draws a map as an SVG document.
///
/// # Errors
/// [`PlotError`] when the backend refuses an element.
pub fn map_svg(fig: &MapFigure) -> Result<String, PlotError> {
    let (lo, hi) = map_view(fig);
    // x is east, y is north: one metre is as many pixels on both axes.
    let (dx, dy) = ((hi.y - lo.y).max(1.0), (hi.x - lo.x).max(1.0));
    let (mut iw, mut ih) = (660.0, 660.0 * dy / dx);
    if ih > 720.0 {
        ih = 720.0;
        iw = 720.0 * dx / dy;
    }
    let (iw, ih) = (iw.round() as u32, ih.round() as u32);
    let plot_w = iw + 2 * MARGIN + Y_LABEL_W;
    let plot_h = ih + 2 * MARGIN + X_LABEL_H;
    let mut entries: Vec<(String, Glyph)> = Vec::new();
    let mut push = |label: &str, g: Glyph| {
        if !label.is_empty() && !entries.iter().any(|(l, _)| l == label) {
            entries.push((label.to_string(), g));
        }
    };
    if !fig.obstacles.is_empty() {
        push("obstacle", Glyph::Fill(colors::OBSTACLE));
        if fig.inflation_m > 0.0 {
            push(
                &format!("obstacle + {:.1} m clearance", fig.inflation_m),
                Glyph::Line(colors::GREY, Stroke::Dashed),
            );
        }
    }
    if !fig.gbs.is_empty() {
        push("ground base station (GBS)", Glyph::Gbs);
    }
    for l in &fig.layers {
        push(&l.label, Glyph::Line(l.color, l.stroke));
    }
    for m in &fig.markers {
        push(&m.label, Glyph::Marker(m.kind));
    }
    let body_h = plot_h.max(legend_height(entries.len()));
    let (w, h) = (plot_w + legend_width(&entries), TITLE_H + body_h);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (title, body) = root.split_vertically(TITLE_H);
        draw_title(&title, &fig.title)?;
        let (plot, legend) = body.split_horizontally(plot_w);
        let (plot, _) = plot.split_vertically(plot_h);
        let mut chart = ChartBuilder::on(&plot)
            .margin(MARGIN)
            .x_label_area_size(X_LABEL_H)
            .y_label_area_size(Y_LABEL_W)
            .build_cartesian_2d(lo.y..hi.y, lo.x..hi.x)
            .map_err(err)?;
        let (xd, yd) = (decimals_for(dx), decimals_for(dy));
        let xf = |v: &f64| format!("{v:.xd$}");
        let yf = |v: &f64| format!("{v:.yd$}");
        chart
            .configure_mesh()
            .x_desc("east (m)")
            .y_desc("north (m)")
            .x_labels(8)
            .y_labels(8)
            .x_label_formatter(&xf)
            .y_label_formatter(&yf)
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 17))
            .light_line_style(RGBColor(238, 238, 238))
            .bold_line_style(RGBColor(215, 215, 215))
            .draw()
            .map_err(err)?;
        let en = |p: &V2| (p.y, p.x);
        for o in &fig.obstacles {
            let pts: Vec<(f64, f64)> = outline_ne(o, 0.0).iter().map(en).collect();
            chart
                .draw_series(std::iter::once(Polygon::new(
                    pts,
                    rgb(colors::OBSTACLE).filled(),
                )))
                .map_err(err)?;
            if fig.inflation_m > 0.0 {
                let mut ring: Vec<(f64, f64)> =
                    outline_ne(o, fig.inflation_m).iter().map(en).collect();
                ring.push(ring[0]);
                chart
                    .draw_series(DashedLineSeries::new(
                        ring,
                        4,
                        3,
                        ShapeStyle::from(&rgb(colors::GREY)).stroke_width(1),
                    ))
                    .map_err(err)?;
            }
        }
        // Scatters first, lines over them.
        let mut order: Vec<&MapLayer> = fig.layers.iter().collect();
        order.sort_by_key(|l| l.stroke != Stroke::Dots);
        for l in order {
            let color = rgb(l.color);
            if l.stroke == Stroke::Dots {
                let inside = l
                    .points_ne_m
                    .iter()
                    .filter(|p| p.x >= lo.x && p.x <= hi.x && p.y >= lo.y && p.y <= hi.y);
                chart
                    .draw_series(inside.map(|p| Circle::new(en(p), 2, color.mix(0.7).filled())))
                    .map_err(err)?;
                continue;
            }
            for run in clip_polyline(&l.points_ne_m, lo, hi) {
                let pts: Vec<(f64, f64)> = run.iter().map(en).collect();
                let style = ShapeStyle::from(&color).stroke_width(2);
                match l.stroke {
                    Stroke::Dashed => chart
                        .draw_series(DashedLineSeries::new(pts, 9, 5, style))
                        .map(|_| ())
                        .map_err(err)?,
                    _ => chart
                        .draw_series(LineSeries::new(pts, style))
                        .map(|_| ())
                        .map_err(err)?,
                }
                if l.stroke == Stroke::SolidWithDots {
                    chart
                        .draw_series(run.iter().map(|p| Circle::new(en(p), 3, color.filled())))
                        .map_err(err)?;
                }
            }
        }
        // GBS squares.
        for (_, p) in &fig.gbs {
            let c = chart.backend_coord(&en(p));
            draw_gbs_square(&root, c)?;
        }
        // Markers, the detection under the onset (they often share a place).
        let mut markers: Vec<&Marker> = fig.markers.iter().collect();
        markers.sort_by_key(|m| m.kind != MarkerKind::Detection);
        for m in markers {
            draw_marker(&root, m.kind, chart.backend_coord(&en(&m.pos_ne_m)))?;
        }
        // GBS names last, on a white box so that nothing covers them: beside the square on the
        // side away from the map's centre (to its left in the right fifth of the map).
        for (name, p) in &fig.gbs {
            let c = chart.backend_coord(&en(p));
            let right = p.y > lo.y + 0.8 * dx;
            let w = (name.chars().count() as f64 * 9.4).ceil() as i32 + 6;
            let x0 = if right { c.0 - 10 - w } else { c.0 + 10 };
            let ty = if p.x > lo.x + 0.5 * dy {
                c.1 - 16
            } else {
                c.1 + 16
            };
            root.draw(&Rectangle::new(
                [(x0, ty - 11), (x0 + w, ty + 11)],
                WHITE.mix(0.85).filled(),
            ))
            .map_err(err)?;
            root.draw(&Text::new(
                name.clone(),
                (x0 + 3, ty),
                text_style(16.0, HPos::Left, VPos::Center),
            ))
            .map_err(err)?;
        }
        draw_legend(&legend, &entries)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

fn range_of(values: impl Iterator<Item = f64>, pad_frac: f64) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let span = (hi - lo).max(1e-9);
    let pad = if hi > lo { span * pad_frac } else { 1.0 };
    (lo - pad, hi + pad)
}

/// Draws a line chart as an SVG document: 660 x 420 px of plot, the legend beside it.
///
/// # Errors
/// [`PlotError`] when the backend refuses an element.
pub fn line_chart_svg(fig: &LineChart) -> Result<String, PlotError> {
    let Some(floor) = fig.x_log_floor else {
        return draw_line_chart(fig, false);
    };
    // Drawn on log10 x, the ticks labelled with the values.
    let f = |x: f64| x.max(floor).log10();
    let mut t = fig.clone();
    t.x_log_floor = None;
    for s in &mut t.series {
        for p in &mut s.points {
            p.0 = f(p.0);
        }
    }
    for v in &mut t.vlines {
        v.x = f(v.x);
    }
    t.x_range = fig.x_range.map(|(a, b)| (f(a), f(b)));
    draw_line_chart(&t, true)
}

/// A tick value with two significant digits or fewer.
fn significant(v: f64) -> String {
    let d = if v >= 10.0 {
        0
    } else if v >= 1.0 {
        1
    } else if v >= 0.1 {
        2
    } else {
        3
    };
    format!("{v:.d$}")
}

fn draw_line_chart(fig: &LineChart, x_log: bool) -> Result<String, PlotError> {
    let (x0, x1) = fig.x_range.unwrap_or_else(|| {
        range_of(
            fig.series
                .iter()
                .flat_map(|s| s.points.iter().map(|p| p.0))
                .chain(fig.vlines.iter().map(|v| v.x)),
            0.02,
        )
    });
    let (y0, y1) = fig.y_range.unwrap_or_else(|| {
        range_of(
            fig.series.iter().flat_map(|s| s.points.iter().map(|p| p.1)),
            0.06,
        )
    });
    let mut entries: Vec<(String, Glyph)> = Vec::new();
    for s in &fig.series {
        if !s.label.is_empty() {
            entries.push((s.label.clone(), Glyph::Line(s.color, s.stroke)));
        }
    }
    for v in &fig.vlines {
        entries.push((v.label.clone(), Glyph::Line(v.color, Stroke::Dashed)));
    }
    let plot_w = 660 + 2 * MARGIN + Y_LABEL_W;
    let plot_h = 420 + 2 * MARGIN + X_LABEL_H;
    let body_h = plot_h.max(legend_height(entries.len()));
    let (w, h) = (plot_w + legend_width(&entries), TITLE_H + body_h);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (title, body) = root.split_vertically(TITLE_H);
        draw_title(&title, &fig.title)?;
        let (plot, legend) = body.split_horizontally(plot_w);
        let (plot, _) = plot.split_vertically(plot_h);
        let mut chart = ChartBuilder::on(&plot)
            .margin(MARGIN)
            .x_label_area_size(X_LABEL_H)
            .y_label_area_size(Y_LABEL_W)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        let (xd, yd) = (fig.x_decimals, fig.y_decimals);
        let xf = |v: &f64| {
            if x_log {
                significant(10f64.powf(*v))
            } else {
                format!("{v:.xd$}")
            }
        };
        let yf = |v: &f64| format!("{v:.yd$}");
        chart
            .configure_mesh()
            .x_desc(fig.x_label.clone())
            .y_desc(fig.y_label.clone())
            .x_labels(10)
            .y_labels(8)
            .x_label_formatter(&xf)
            .y_label_formatter(&yf)
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 17))
            .light_line_style(RGBColor(238, 238, 238))
            .bold_line_style(RGBColor(215, 215, 215))
            .draw()
            .map_err(err)?;
        for v in &fig.vlines {
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(v.x, y0), (v.x, y1)],
                    6,
                    4,
                    ShapeStyle::from(&rgb(v.color)).stroke_width(2),
                ))
                .map_err(err)?;
        }
        for s in &fig.series {
            let color = rgb(s.color);
            let style = ShapeStyle::from(&color).stroke_width(2);
            let finite: Vec<V2> = s
                .points
                .iter()
                .filter(|p| p.0.is_finite() && p.1.is_finite())
                .map(|p| V2::new(p.0, p.1))
                .collect();
            // Lines cut at the plot's edges; dots outside it left out.
            let (blo, bhi) = (V2::new(x0, y0), V2::new(x1, y1));
            for run in clip_polyline(&finite, blo, bhi) {
                let run: Vec<(f64, f64)> = run.iter().map(|p| (p.x, p.y)).collect();
                match s.stroke {
                    Stroke::Solid | Stroke::SolidWithDots => {
                        chart
                            .draw_series(LineSeries::new(run, style))
                            .map_err(err)?;
                    }
                    Stroke::Dashed => {
                        chart
                            .draw_series(DashedLineSeries::new(run, 9, 5, style))
                            .map_err(err)?;
                    }
                    Stroke::Dots => {}
                }
            }
            let pts: Vec<(f64, f64)> = finite
                .iter()
                .filter(|p| p.x >= x0 && p.x <= x1 && p.y >= y0 && p.y <= y1)
                .map(|p| (p.x, p.y))
                .collect();
            if matches!(s.stroke, Stroke::Dots | Stroke::SolidWithDots) {
                let r = if s.stroke == Stroke::Dots { 2 } else { 4 };
                chart
                    .draw_series(pts.iter().map(|p| Circle::new(*p, r, color.filled())))
                    .map_err(err)?;
            }
        }
        draw_legend(&legend, &entries)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_are_cut_to_the_box() {
        let (lo, hi) = (V2::new(0.0, 0.0), V2::new(10.0, 10.0));
        let (a, b) = clip_segment(V2::new(-5.0, 5.0), V2::new(15.0, 5.0), lo, hi).unwrap();
        assert!((a - V2::new(0.0, 5.0)).norm() < 1e-12 && (b - V2::new(10.0, 5.0)).norm() < 1e-12);
        assert!(clip_segment(V2::new(-5.0, -5.0), V2::new(-1.0, 20.0), lo, hi).is_none());
        // Out and back in: two runs.
        let runs = clip_polyline(
            &[
                V2::new(5.0, 5.0),
                V2::new(20.0, 5.0),
                V2::new(20.0, 8.0),
                V2::new(5.0, 8.0),
            ],
            lo,
            hi,
        );
        assert_eq!(runs.len(), 2);
    }

    #[test]
    fn a_map_has_its_axes_legend_and_gbs_names() {
        let fig = MapFigure {
            title: "test".into(),
            obstacles: vec![Obstacle::Circle {
                center_ne_m: V2::new(50.0, 50.0),
                radius_m: 10.0,
            }],
            inflation_m: 1.0,
            gbs: vec![("GBS 1".into(), V2::new(0.0, 0.0))],
            layers: vec![MapLayer {
                label: "true path".into(),
                color: colors::BLUE,
                stroke: Stroke::Solid,
                points_ne_m: vec![V2::new(0.0, 10.0), V2::new(100.0, 90.0)],
            }],
            markers: vec![Marker {
                kind: MarkerKind::Start,
                label: "start".into(),
                pos_ne_m: V2::new(0.0, 10.0),
            }],
            view_ne_m: None,
        };
        let svg = map_svg(&fig).unwrap();
        for s in [
            "east (m)",
            "north (m)",
            "GBS 1",
            "true path",
            "start",
            "<svg",
        ] {
            assert!(svg.contains(s), "{s}");
        }
    }
}
