//! The experiment's figures, as PNG files (plotters, bitmap backend, with
//! an embedded DejaVu Sans so that no system font library is needed). Each
//! figure carries its title, axes with units and a legend.
//!
//! Here are the shared pieces (errors, the font, the colours, [`draw_png`],
//! [`legend`]) and [`experiment_figures`]; the charts (evolution, bubble,
//! cancellations, OD flows) are in `charts`, the maps (snapshot, partition,
//! Voronoi) in `maps`.

mod charts;
mod maps;

use std::path::{Path, PathBuf};
use std::sync::Once;

use amod_city::City;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::experiment::{ExperimentResults, ROWS, RunOutcome};
use charts::{bubble, cancellations, evolution, od_flows};
use maps::{partition_map, snapshot_map, voronoi};

/// The files [`experiment_figures`] writes.
pub const EXPERIMENT_FIGURES: [&str; 7] = [
    "evolution.png",
    "bubble.png",
    "cancellations.png",
    "snapshot.png",
    "partition.png",
    "od_flows.png",
    "voronoi.png",
];

/// Why a figure could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum FigureError {
    /// Drawing or writing the file.
    #[error("cannot draw {path}: {message}")]
    Draw {
        /// The file.
        path: PathBuf,
        /// What plotters said.
        message: String,
    },
    /// The results lack what the figure shows.
    #[error("cannot draw {figure}: {missing}")]
    Missing {
        /// The figure.
        figure: &'static str,
        /// What is missing.
        missing: String,
    },
}

/// Text of every figure.
pub const FONT: &str = "sans-serif";

/// Registers the embedded font as [`FONT`], once per process.
fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../../assets/DejaVuSans.ttf");
        if plotters::style::register_font(FONT, FontStyle::Normal, bytes).is_err() {
            tracing::warn!("the embedded font did not load: figures will lack text");
        }
    });
}

/// The region colours (matplotlib's tab10), cycled.
pub fn region_color(region: usize) -> RGBColor {
    const TAB10: [(u8, u8, u8); 10] = [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (127, 127, 127),
        (188, 189, 34),
        (23, 190, 207),
    ];
    let (r, g, b) = TAB10[region % TAB10.len()];
    RGBColor(r, g, b)
}

/// A drawing area for `path`, white, `size` pixels.
pub type Canvas<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// Draws into a new PNG file at `path` with `draw`, mapping every plotters
/// error to a [`FigureError`] naming the file.
pub fn draw_png(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&Canvas<'_>) -> Result<(), Box<dyn std::error::Error>>,
) -> Result<(), FigureError> {
    register_font();
    let fail = |message: String| FigureError::Draw {
        path: path.to_owned(),
        message,
    };
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
    draw(&root).map_err(|e| fail(e.to_string()))?;
    root.present().map_err(|e| fail(e.to_string()))
}

/// Writes the seven experiment figures into `dir`.
pub fn experiment_figures(
    dir: &Path,
    city: &City,
    results: &ExperimentResults,
) -> Result<(), FigureError> {
    let first_seed = results
        .outcomes
        .iter()
        .map(|o| o.seed)
        .min()
        .ok_or(FigureError::Missing {
            figure: "evolution.png",
            missing: "no runs".into(),
        })?;
    let first: Vec<&RunOutcome> = results
        .outcomes
        .iter()
        .filter(|o| o.seed == first_seed)
        .collect();
    evolution(&dir.join("evolution.png"), city, &first, first_seed)?;
    let full = first
        .iter()
        .find(|o| ROWS[o.row].key == "upper+lower")
        .ok_or(FigureError::Missing {
            figure: "bubble.png",
            missing: "no upper + lower run".into(),
        })?;
    let alpha0 = results.alpha0.as_ref().ok_or(FigureError::Missing {
        figure: "bubble.png",
        missing: "no α = 0 run".into(),
    })?;
    let alpha = city.scenario.upper.alpha;
    let pair = [
        ("α = 0".to_owned(), &alpha0.report),
        (format!("α = {alpha}"), &full.report),
    ];
    bubble(&dir.join("bubble.png"), city, &pair, first_seed)?;
    cancellations(&dir.join("cancellations.png"), city, &pair, first_seed)?;
    let snapshot = full.result.snapshot.as_ref().ok_or(FigureError::Missing {
        figure: "snapshot.png",
        missing: "no fleet snapshot in the upper + lower run".into(),
    })?;
    snapshot_map(&dir.join("snapshot.png"), city, snapshot, first_seed)?;
    partition_map(&dir.join("partition.png"), city)?;
    od_flows(&dir.join("od_flows.png"), city, first_seed)?;
    voronoi(&dir.join("voronoi.png"), city, &snapshot.1)?;
    Ok(())
}

/// Draws the legend of `chart` at `position`: `size`-point text on white
/// (`opacity` of the background), framed in black.
pub fn legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
    size: u32,
    opacity: f64,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart
        .configure_series_labels()
        .position(position)
        .label_font((FONT, size))
        .background_style(WHITE.mix(opacity))
        .border_style(BLACK)
        .draw()
}
