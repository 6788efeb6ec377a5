//! Writes a sample chart (two series, one with a 95% band) to the path in
//! the first argument (default `sample.png`), to look at the rendering.

use harness_plots::{Chart, Series, write_png};

fn main() -> Result<(), harness_plots::PlotError> {
    let path = std::env::args().nth(1).unwrap_or_else(|| "sample.png".into());
    let chart = Chart::new("Collision rate vs initial_gap", "initial_gap (m)", "collision rate")
        .series(
            Series::new("idm", vec![(3.0, 0.4), (8.0, 0.2), (15.0, 0.05)]).with_band(vec![
                (3.0, 0.3, 0.5),
                (8.0, 0.12, 0.3),
                (15.0, 0.01, 0.12),
            ]),
        )
        .series(Series::new(
            "constant_velocity",
            vec![(3.0, 0.7), (8.0, 0.5), (15.0, 0.3)],
        ));
    write_png(std::path::Path::new(&path), &chart)
}
