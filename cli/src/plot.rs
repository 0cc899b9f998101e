//! Every picture the CLI draws: the fields (PNG), trajectories, metrics and
//! the demo's tables (SVG). Commands build the data and call these; no
//! command draws on its own.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Result, bail};
use plotters::prelude::*;
use tactile::frame::RgbImage;
use tactile_sim::eval::{Aggregate, TrialReport};
use tactile_sim::profile::Profile;

/// Registers DejaVu Sans for the labels; false if it is not installed.
pub fn register_font() -> bool {
    const CANDIDATES: [&str; 2] = [
        "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
        "/usr/share/fonts/TTF/DejaVuSans.ttf",
    ];
    for path in CANDIDATES {
        if let Ok(bytes) = std::fs::read(path) {
            // plotters keeps fonts for the life of the process.
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                return true;
            }
        }
    }
    false
}

const TITLE_H: u32 = 28;
const GAP: u32 = 8;

/// The fields picture (PNG): per sensor the current image with the shear
/// field, its irrotational part and its solenoidal part as arrows.
pub fn draw_fields(
    out: &Path,
    images: [&RgbImage; 2],
    sf: &[Vec<Vec<f32>>],
    hhd: &[Vec<Vec<f32>>],
    fonts: bool,
) -> Result<()> {
    let (rows, cols) = images[0].size();
    let (pw, ph) = (cols as u32, rows as u32);
    let width = 3 * pw + 4 * GAP;
    let height = 2 * (ph + TITLE_H) + 3 * GAP;
    let mut buf = vec![255u8; (width * height * 3) as usize];
    // Paint the images first (dimmed for the HHD panels) straight into the
    // frame buffer, then draw on top with plotters.
    for (s, image) in images.iter().enumerate() {
        for panel in 0..3u32 {
            let (x0, y0) = panel_origin(panel, s as u32, pw, ph);
            let dim = if panel == 0 { 1.0 } else { 0.45 };
            for y in 0..rows {
                let src = &image.as_bytes()[y * cols * 3..(y + 1) * cols * 3];
                let at = (((y0 + y as u32) * width + x0) * 3) as usize;
                for (d, &v) in buf[at..at + cols * 3].iter_mut().zip(src) {
                    *d = (f32::from(v) * dim + 255.0 * (1.0 - dim) * 0.15) as u8;
                }
            }
        }
    }
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        let panels = [
            ("shear field", [0usize, 1], RGBColor(255, 220, 0)),
            ("irrotational (press)", [2, 3], RGBColor(255, 90, 60)),
            ("solenoidal (twist)", [0, 1], RGBColor(80, 200, 255)),
        ];
        for s in 0..2usize {
            for (p, (title, comps, colour)) in panels.iter().enumerate() {
                let (u, v) = if p == 0 {
                    (&sf[2 * s + comps[0]], &sf[2 * s + comps[1]])
                } else {
                    (&hhd[4 * s + comps[0]], &hhd[4 * s + comps[1]])
                };
                let (x0, y0) = panel_origin(p as u32, s as u32, pw, ph);
                let peak = max_norm(u, v);
                if fonts {
                    let side = if s == 0 { "left" } else { "right" };
                    let label = format!("{side}: {title}, max {peak:.2} px");
                    root.draw(&Text::new(
                        label,
                        (x0 as i32, y0 as i32 - TITLE_H as i32 + 6),
                        ("sans-serif", 17).into_font().color(&BLACK),
                    ))?;
                }
                draw_arrows(&root, (x0, y0), (rows, cols), u, v, peak, *colour)?;
            }
        }
        root.present()?;
    }
    let image = RgbImage::from_vec(height as usize, width as usize, buf)?;
    tactile::image_io::write_png(out, &image)?;
    Ok(())
}

fn panel_origin(panel: u32, side: u32, pw: u32, ph: u32) -> (u32, u32) {
    (
        GAP + panel * (pw + GAP),
        GAP + TITLE_H + side * (ph + TITLE_H + GAP),
    )
}

/// One arrow per grid cell from its centre, scaled so the longest is 1.2
/// cells long.
fn draw_arrows<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    origin: (u32, u32),
    (rows, cols): (usize, usize),
    u: &[Vec<f32>],
    v: &[Vec<f32>],
    peak: f32,
    colour: RGBColor,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let (gr, gc) = (u.len(), u.first().map_or(0, Vec::len));
    if gr == 0 || gc == 0 {
        bail!("empty grid");
    }
    let cell = (rows as f32 / gr as f32).min(cols as f32 / gc as f32);
    let scale = if peak > 0.0 { 1.2 * cell / peak } else { 0.0 };
    let style = ShapeStyle::from(&colour).stroke_width(2);
    for y in 0..gr {
        for x in 0..gc {
            let cx = origin.0 as f32 + (x as f32 + 0.5) * cols as f32 / gc as f32;
            let cy = origin.1 as f32 + (y as f32 + 0.5) * rows as f32 / gr as f32;
            let (dx, dy) = (u[y][x] * scale, v[y][x] * scale);
            let (tx, ty) = (cx + dx, cy + dy);
            root.draw(&Circle::new((cx as i32, cy as i32), 1, style.filled()))?;
            if dx.hypot(dy) < 1.5 {
                continue;
            }
            root.draw(&PathElement::new(
                vec![(cx as i32, cy as i32), (tx as i32, ty as i32)],
                style,
            ))?;
            // Arrow head: two short strokes back from the tip.
            let (len, angle) = (dx.hypot(dy), dy.atan2(dx));
            let head = (0.3 * len).clamp(3.0, 8.0);
            for turn in [2.6f32, -2.6] {
                let a = angle + turn;
                let hx = tx + head * a.cos();
                let hy = ty + head * a.sin();
                root.draw(&PathElement::new(
                    vec![(tx as i32, ty as i32), (hx as i32, hy as i32)],
                    style,
                ))?;
            }
        }
    }
    Ok(())
}

/// The longest arrow of the field `(u, v)`.
pub fn max_norm(u: &[Vec<f32>], v: &[Vec<f32>]) -> f32 {
    u.iter()
        .flatten()
        .zip(v.iter().flatten())
        .map(|(a, b)| a.hypot(*b))
        .fold(0.0, f32::max)
}

/// One colour per series (matplotlib's first six).
pub const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// Trajectories against the straight line and the goal tolerance (like the
/// paper's Fig. 5): top view (x, y) and side view (x, z).
pub fn draw_trajectories(
    path: &Path,
    profile: &Profile,
    trials: &[TrialReport],
    fonts: bool,
) -> Result<()> {
    let root = SVGBackend::new(path, (1000, 480)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((1, 2));
    let ws = profile.robot.workspace;
    let tolerance = tactile_sim::eval::SUCCESS_FRACTION * ws.longest_side();
    for (panel, (a, b, label)) in panels.iter().zip([
        (0usize, 1usize, "top view: x, y (m)"),
        (0, 2, "side view: x, z (m)"),
    ]) {
        let pad = |i: usize| 0.05 * (ws.max[i] - ws.min[i]);
        let mut chart = ChartBuilder::on(panel)
            .margin(12)
            .x_label_area_size(if fonts { 30 } else { 0 })
            .y_label_area_size(if fonts { 50 } else { 0 })
            .caption(
                if fonts {
                    format!("{} — {label}", profile.robot.name)
                } else {
                    String::new()
                },
                ("sans-serif", 16),
            )
            .build_cartesian_2d(
                ws.min[a] - pad(a)..ws.max[a] + pad(a),
                ws.min[b] - pad(b)..ws.max[b] + pad(b),
            )?;
        if fonts {
            chart.configure_mesh().light_line_style(WHITE).draw()?;
        }
        chart.draw_series(std::iter::once(Rectangle::new(
            [(ws.min[a], ws.min[b]), (ws.max[a], ws.max[b])],
            BLACK.stroke_width(1),
        )))?;
        for (k, t) in trials.iter().enumerate() {
            let colour = COLOURS[k % COLOURS.len()];
            let (start, goal) = (t.trajectory.start, t.trajectory.goal);
            let circle: Vec<(f64, f64)> = (0..=64)
                .map(|k| {
                    let t = k as f64 / 64.0 * std::f64::consts::TAU;
                    (goal[a] + tolerance * t.cos(), goal[b] + tolerance * t.sin())
                })
                .collect();
            chart.draw_series(std::iter::once(PathElement::new(
                circle,
                RGBColor(120, 120, 120).stroke_width(1),
            )))?;
            chart.draw_series(std::iter::once(Cross::new(
                (goal[a], goal[b]),
                6,
                RED.stroke_width(2),
            )))?;
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(start[a], start[b]), (goal[a], goal[b])],
                RGBColor(160, 160, 160).stroke_width(1),
            )))?;
            let points: Vec<(f64, f64)> = t.trajectory.path.iter().map(|p| (p[a], p[b])).collect();
            chart.draw_series(std::iter::once(PathElement::new(
                points,
                colour.stroke_width(2),
            )))?;
            chart.draw_series(std::iter::once(Circle::new(
                (start[a], start[b]),
                4,
                colour.filled(),
            )))?;
        }
    }
    root.present()?;
    Ok(())
}

/// The metrics of `trials` and their `aggregate` as a table under `title`.
pub fn draw_metrics(
    path: &Path,
    title: &str,
    trials: &[TrialReport],
    aggregate: &Aggregate,
    fonts: bool,
) -> Result<()> {
    let rows = trials.len() + 2;
    let root = SVGBackend::new(path, (820, (rows as u32 + 1) * 26 + 20)).into_drawing_area();
    root.fill(&WHITE)?;
    if !fonts {
        root.present()?;
        return Ok(());
    }
    let opt = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.4}"));
    let header = [
        "trial",
        "success",
        "Fréchet (m)",
        "RMSE (m)",
        "inefficiency",
        "force (N)",
        "duration (s)",
    ];
    let mut lines: Vec<[String; 7]> = vec![header.map(str::to_string)];
    for t in trials {
        let m = &t.metrics;
        lines.push([
            t.trial.to_string(),
            m.success.to_string(),
            format!("{:.4}", m.frechet_m),
            opt(m.rmse_m),
            opt(m.path_inefficiency),
            format!("{:.2}", m.resistive_force_n),
            opt(m.duration_s),
        ]);
    }
    let a = aggregate;
    lines.push([
        "all".into(),
        format!("{:.0} %", a.success_rate * 100.0),
        format!("{:.4}", a.frechet_m),
        opt(a.rmse_m),
        opt(a.path_inefficiency),
        format!("{:.2}", a.resistive_force_n),
        opt(a.duration_s),
    ]);
    root.draw(&Text::new(title, (10, 8), ("sans-serif", 16).into_font()))?;
    for (r, line) in lines.iter().enumerate() {
        for (c, cell) in line.iter().enumerate() {
            let style = if r == 0 || r == lines.len() - 1 {
                ("sans-serif", 15).into_font().style(FontStyle::Bold)
            } else {
                ("sans-serif", 15).into_font()
            };
            root.draw(&Text::new(
                cell.clone(),
                (10 + c as i32 * 115, 36 + r as i32 * 26),
                style,
            ))?;
        }
    }
    root.present()?;
    Ok(())
}

/// One method's row of the demo's tables, per robot in column order.
#[derive(Debug, Clone, PartialEq)]
pub struct TableRow {
    /// The method (`no-move`, `linear-SF`, `HHD-SFE-PT`, ...).
    pub method: String,
    /// Table I: Fréchet distance from the straight line, mm, as (mean,
    /// std over the goals), per robot.
    pub frechet_mm: Vec<(f64, f64)>,
    /// Table II: success rate, %, per robot.
    pub success_pct: Vec<f64>,
}

/// Size of the tables picture, and of one chart's margins.
const TABLES_W: f64 = 1100.0;
const TABLES_H: f64 = 470.0;
const CHART_LEFT: f64 = 62.0;
const CHART_RIGHT: f64 = 18.0;
const CHART_TOP: f64 = 48.0;
const CHART_BOTTOM: f64 = 96.0;

/// The (bar height, spread) of a row at robot `p`.
type BarValue = fn(&TableRow, usize) -> (f64, Option<f64>);

/// One chart of [`tables_svg`]: which table, and its values per row and robot.
struct Chart<'a> {
    id: &'a str,
    title: &'a str,
    /// (bar height, spread) of row `m`, robot `p`.
    value: BarValue,
    /// The value as its label says it.
    label: fn(f64) -> String,
    /// The top of the axis, when fixed.
    top: Option<f64>,
}

/// Tables I and II as two bar charts side by side, written as plain SVG
/// (readable without fonts at drawing time, and by tests): Table I's chart
/// has the Fréchet distances only (bars the mean, whiskers ± std), Table
/// II's the success rates only. Every method has a bar at every robot,
/// labelled with its value; a zero-height bar also gets a marker on the
/// axis, so a method that never succeeds is still seen. Each x axis names
/// every robot of `robots`.
///
/// Each chart is a `<g class="chart">` (`id` `table-1`, `table-2`); each
/// bar a `<rect class="bar">` with `data-method`, `data-robot` and
/// `data-value`, its label a `<text class="value">` with the same data.
pub fn tables_svg(robots: &[&str], rows: &[TableRow]) -> String {
    let frechet = |r: &TableRow, p: usize| {
        let (mean, std) = r.frechet_mm.get(p).copied().unwrap_or((f64::NAN, f64::NAN));
        (mean, Some(std))
    };
    let success =
        |r: &TableRow, p: usize| (r.success_pct.get(p).copied().unwrap_or(f64::NAN), None);
    let charts = [
        Chart {
            id: "table-1",
            title: "Table I. Fréchet distance (mm), lower is better",
            value: frechet,
            label: |v| format!("{v:.1}"),
            top: None,
        },
        Chart {
            id: "table-2",
            title: "Table II. Success rate (%), higher is better",
            value: success,
            label: |v| format!("{v:.0}"),
            top: Some(100.0),
        },
    ];
    let mut svg = String::new();
    let _ = writeln!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{TABLES_W}" height="{TABLES_H}" viewBox="0 0 {TABLES_W} {TABLES_H}" font-family="DejaVu Sans, Arial, sans-serif">"#
    );
    let _ = writeln!(
        svg,
        r#"<rect width="{TABLES_W}" height="{TABLES_H}" fill="white"/>"#
    );
    let width = TABLES_W / charts.len() as f64;
    for (k, chart) in charts.iter().enumerate() {
        draw_chart(&mut svg, chart, k as f64 * width, width, robots, rows);
    }
    svg += "</svg>\n";
    svg
}

/// Writes [`tables_svg`] to `path`.
pub fn draw_tables(path: &Path, robots: &[&str], rows: &[TableRow]) -> Result<()> {
    std::fs::write(path, tables_svg(robots, rows))
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))
}

/// A round axis top at or above `max` (1, 2 or 5 times a power of ten per
/// tick, five ticks or fewer).
fn nice_top(max: f64) -> (f64, f64) {
    let max = if max.is_finite() && max > 0.0 {
        max
    } else {
        1.0
    };
    let rough = max / 5.0;
    let power = 10f64.powf(rough.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|f| f * power)
        .find(|s| *s >= rough)
        .unwrap_or(10.0 * power);
    ((max / step).ceil() * step, step)
}

fn draw_chart(
    svg: &mut String,
    chart: &Chart<'_>,
    x0: f64,
    width: f64,
    robots: &[&str],
    rows: &[TableRow],
) {
    let (left, right) = (x0 + CHART_LEFT, x0 + width - CHART_RIGHT);
    let (top_y, base_y) = (CHART_TOP, TABLES_H - CHART_BOTTOM);
    let finite = |v: f64| if v.is_finite() { v.max(0.0) } else { 0.0 };
    let highest = rows
        .iter()
        .flat_map(|r| (0..robots.len()).map(move |p| (chart.value)(r, p)))
        .map(|(v, spread)| finite(v) + spread.map_or(0.0, finite))
        .fold(0.0, f64::max);
    let (top, step) = match chart.top {
        Some(top) => (top, top / 4.0),
        None => nice_top(highest * 1.05),
    };
    let y_of = |v: f64| base_y - finite(v).min(top) / top * (base_y - top_y);
    let _ = writeln!(svg, r#"<g class="chart" id="{}">"#, chart.id);
    let _ = writeln!(
        svg,
        r#"<text class="title" x="{:.1}" y="26" font-size="15" text-anchor="middle">{}</text>"#,
        (left + right) / 2.0,
        escape(chart.title)
    );
    // The y axis, its ticks and light grid lines.
    let ticks = (top / step).round() as usize;
    for t in 0..=ticks {
        let v = t as f64 * step;
        let y = y_of(v);
        let _ = writeln!(
            svg,
            r##"<line x1="{left:.1}" y1="{y:.1}" x2="{right:.1}" y2="{y:.1}" stroke="#e0e0e0"/><text class="tick" x="{:.1}" y="{:.1}" font-size="11" text-anchor="end">{}</text>"##,
            left - 6.0,
            y + 4.0,
            (chart.label)(v)
        );
    }
    let _ = writeln!(
        svg,
        r#"<line x1="{left:.1}" y1="{top_y:.1}" x2="{left:.1}" y2="{base_y:.1}" stroke="black"/><line x1="{left:.1}" y1="{base_y:.1}" x2="{right:.1}" y2="{base_y:.1}" stroke="black"/>"#
    );
    let group = (right - left) / robots.len().max(1) as f64;
    let n = rows.len().max(1) as f64;
    let slot = 0.8 * group / n;
    for (p, robot) in robots.iter().enumerate() {
        let centre = left + (p as f64 + 0.5) * group;
        let _ = writeln!(
            svg,
            r#"<text class="robot" x="{centre:.1}" y="{:.1}" font-size="13" text-anchor="middle">{}</text>"#,
            base_y + 20.0,
            escape(robot)
        );
        for (m, row) in rows.iter().enumerate() {
            let (value, spread) = (chart.value)(row, p);
            let colour = hex(COLOURS[m % COLOURS.len()]);
            let x = left + p as f64 * group + 0.1 * group + m as f64 * slot;
            let (w, mid) = (0.85 * slot, x + 0.425 * slot);
            let y = y_of(value);
            let data = format!(
                r#"data-method="{}" data-robot="{}" data-value="{}""#,
                escape(&row.method),
                escape(robot),
                if value.is_finite() {
                    value.to_string()
                } else {
                    "NaN".into()
                }
            );
            let _ = writeln!(
                svg,
                r#"<rect class="bar" {data} x="{x:.2}" y="{y:.2}" width="{w:.2}" height="{:.2}" fill="{colour}"/>"#,
                base_y - y
            );
            if base_y - y < 1.0 {
                let _ = writeln!(
                    svg,
                    r#"<line class="zero-marker" {data} x1="{x:.2}" y1="{:.2}" x2="{:.2}" y2="{:.2}" stroke="{colour}" stroke-width="3"/>"#,
                    base_y - 1.5,
                    x + w,
                    base_y - 1.5
                );
            }
            let mut label_y = y;
            if let Some(s) = spread.filter(|s| s.is_finite() && *s > 0.0 && value.is_finite()) {
                let (lo, hi) = (y_of(value - s), y_of(value + s));
                let _ = writeln!(
                    svg,
                    r#"<line class="spread" {data} x1="{mid:.2}" y1="{lo:.2}" x2="{mid:.2}" y2="{hi:.2}" stroke="black"/>"#
                );
                label_y = label_y.min(hi);
            }
            let label = if value.is_finite() {
                (chart.label)(value)
            } else {
                "n/a".into()
            };
            let _ = writeln!(
                svg,
                r#"<text class="value" {data} x="{mid:.2}" y="{:.2}" font-size="10" text-anchor="middle">{label}</text>"#,
                label_y - 4.0
            );
        }
    }
    // The legend, under the robots.
    let mut x = left;
    for (m, row) in rows.iter().enumerate() {
        let colour = hex(COLOURS[m % COLOURS.len()]);
        let _ = writeln!(
            svg,
            r#"<g class="legend"><rect x="{x:.1}" y="{:.1}" width="12" height="12" fill="{colour}"/><text x="{:.1}" y="{:.1}" font-size="12">{}</text></g>"#,
            base_y + 44.0,
            x + 16.0,
            base_y + 54.0,
            escape(&row.method)
        );
        x += 24.0 + 7.5 * row.method.chars().count() as f64;
    }
    svg.push_str("</g>\n");
}

fn hex(c: RGBColor) -> String {
    format!("#{:02x}{:02x}{:02x}", c.0, c.1, c.2)
}

/// Text for SVG content and attribute values.
fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use std::collections::HashMap;

    use super::*;

    const ROBOTS: [&str; 4] = ["LBR Med", "Panda", "3D Gantry", "duAro1"];

    /// Three methods as the demo has them: a baseline that never moves
    /// (large distances, above 100 mm, and no success), one with zeros in
    /// both tables, and one that always succeeds.
    fn report() -> Vec<TableRow> {
        vec![
            TableRow {
                method: "no-move".into(),
                frechet_mm: vec![(150.2, 0.0), (140.0, 3.0), (161.0, 1.0), (120.0, 2.0)],
                success_pct: vec![0.0; 4],
            },
            TableRow {
                method: "linear-SF".into(),
                frechet_mm: vec![(40.0, 5.0), (0.0, 0.0), (55.5, 2.5), (30.0, 1.0)],
                success_pct: vec![100.0 / 3.0, 0.0, 200.0 / 3.0, 100.0],
            },
            TableRow {
                method: "HHD-SFE-PT".into(),
                frechet_mm: vec![(12.5, 1.5), (8.25, 0.5), (20.0, 4.0), (9.0, 0.3)],
                success_pct: vec![100.0; 4],
            },
        ]
    }

    fn attr(n: roxmltree::Node<'_, '_>, name: &str) -> String {
        n.attribute(name)
            .unwrap_or_else(|| panic!("<{}> has no {name}", n.tag_name().name()))
            .to_string()
    }

    fn num(n: roxmltree::Node<'_, '_>, name: &str) -> f64 {
        attr(n, name).parse().unwrap()
    }

    /// Elements of class `class` in `chart`, by (method, robot).
    fn by_bar<'a, 'i>(
        chart: roxmltree::Node<'a, 'i>,
        class: &str,
    ) -> HashMap<(String, String), roxmltree::Node<'a, 'i>> {
        chart
            .descendants()
            .filter(|n| n.attribute("class") == Some(class))
            .map(|n| ((attr(n, "data-method"), attr(n, "data-robot")), n))
            .collect()
    }

    /// Checks one chart against the values `want(row, robot)` of its own
    /// table; `precision` is how far a label may round.
    fn check_chart(
        doc: &roxmltree::Document<'_>,
        id: &str,
        title: &str,
        want: impl Fn(&TableRow, usize) -> f64,
        precision: f64,
    ) {
        let chart = doc
            .descendants()
            .find(|n| n.attribute("id") == Some(id))
            .unwrap_or_else(|| panic!("no chart {id}"));
        let heading = chart
            .descendants()
            .find(|n| n.attribute("class") == Some("title"))
            .and_then(|n| n.text())
            .unwrap_or_default();
        assert!(heading.contains(title), "{id}: {heading:?}");
        // Every robot named under the chart, in the table's order.
        let robots: Vec<&str> = chart
            .descendants()
            .filter(|n| n.attribute("class") == Some("robot"))
            .filter_map(|n| n.text())
            .collect();
        assert_eq!(robots, ROBOTS, "{id}: the x axis");
        let bars = by_bar(chart, "bar");
        let labels = by_bar(chart, "value");
        let markers = by_bar(chart, "zero-marker");
        let rows = report();
        assert_eq!(
            bars.len(),
            rows.len() * ROBOTS.len(),
            "{id}: one bar per method and robot"
        );
        // Pixels per unit, from the tallest bar.
        let (tallest, scale) = rows
            .iter()
            .flat_map(|r| (0..4).map(move |p| (r, p)))
            .map(|(r, p)| {
                let bar = bars[&(r.method.clone(), ROBOTS[p].to_string())];
                (want(r, p), num(bar, "height"))
            })
            .fold((0.0, 0.0), |a, b| if b.0 > a.0 { b } else { a });
        let px_per_unit = scale / tallest;
        for row in &rows {
            for (p, robot) in ROBOTS.iter().enumerate() {
                let key = (row.method.clone(), robot.to_string());
                let value = want(row, p);
                let bar = bars
                    .get(&key)
                    .unwrap_or_else(|| panic!("{id}: no bar for {key:?}"));
                assert!(
                    (num(*bar, "data-value") - value).abs() < 1e-9,
                    "{id} {key:?}: data-value {} for {value}",
                    attr(*bar, "data-value")
                );
                let height = num(*bar, "height");
                assert!(
                    (height - value * px_per_unit).abs() < 0.02,
                    "{id} {key:?}: height {height} is not {value} at {px_per_unit} px per unit"
                );
                let label = labels[&key].text().unwrap_or_default();
                let shown: f64 = label.parse().unwrap_or(f64::NAN);
                assert!(
                    (shown - value).abs() <= precision,
                    "{id} {key:?}: label {label:?} for {value}"
                );
                if value == 0.0 {
                    assert!(
                        markers.contains_key(&key),
                        "{id} {key:?}: a zero bar has a marker"
                    );
                }
            }
        }
    }

    #[test]
    fn each_chart_has_its_own_tables_numbers_every_bar_and_every_robot() {
        let svg = tables_svg(&ROBOTS, &report());
        let doc = roxmltree::Document::parse(&svg).expect("the SVG is well-formed XML");
        check_chart(
            &doc,
            "table-1",
            "Fréchet distance (mm)",
            |r, p| r.frechet_mm[p].0,
            0.05 + 1e-9,
        );
        check_chart(
            &doc,
            "table-2",
            "Success rate (%)",
            |r, p| r.success_pct[p],
            0.5 + 1e-9,
        );
        // The legend names every method in each chart.
        let legend: Vec<&str> = doc
            .descendants()
            .filter(|n| n.attribute("class") == Some("legend"))
            .filter_map(|n| n.children().find_map(|c| c.text()))
            .collect();
        assert_eq!(legend, ["no-move", "linear-SF", "HHD-SFE-PT"].repeat(2));
    }

    #[test]
    fn names_are_escaped_and_missing_values_do_not_panic() {
        let rows = vec![TableRow {
            method: "a<b & \"c\"".into(),
            frechet_mm: vec![(f64::NAN, f64::NAN)],
            success_pct: vec![],
        }];
        let svg = tables_svg(&["x&y"], &rows);
        let doc = roxmltree::Document::parse(&svg).expect("well-formed");
        let bars: Vec<_> = doc
            .descendants()
            .filter(|n| n.attribute("class") == Some("bar"))
            .collect();
        assert_eq!(bars.len(), 2);
        assert!(
            bars.iter()
                .all(|b| b.attribute("data-method") == Some("a<b & \"c\""))
        );
        assert!(
            bars.iter()
                .all(|b| b.attribute("data-robot") == Some("x&y"))
        );
        assert!(bars.iter().all(|b| b.attribute("height") == Some("0.00")));
    }

    #[test]
    fn axis_tops_are_round() {
        assert_eq!(nice_top(161.0 * 1.05), (200.0, 50.0));
        assert_eq!(nice_top(9.0), (10.0, 2.0));
        assert_eq!(nice_top(0.0), (1.0, 0.2));
        assert_eq!(nice_top(f64::NAN), (1.0, 0.2));
    }
}
