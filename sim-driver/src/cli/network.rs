//! `amod-sim network`: a scenario's city, regions and demand, as text or
//! JSON, and with `--export DIR` the files an outside simulator needs.

use sim_driver::export::{self, Export};
use sim_driver::network_report::NetworkReport;

use super::ScenarioArgs;

/// Arguments of `amod-sim network`.
#[derive(Debug, clap::Args)]
pub struct NetworkArgs {
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// Seed of the sampled requests (default: the scenario's first seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
    /// Also write the city for an outside simulator into DIR (created if
    /// missing): network.graphml (the cleaned network as OSMnx GraphML: node
    /// ids as on the wire, x/y, edge length, speed_kph and travel_time in
    /// seconds), regions.json (each node's region, L^IJ, Φ, the paper match)
    /// and timing.json (T_l, T_u, N, T_ini, T_m, T_w, the warm-up, the
    /// window, the tick numbering); and the run of --seed an outside
    /// simulator replays: run.json, requests.csv (the request stream
    /// `amod-sim run --seed` issues: id, issue_s, origin, destination) and
    /// fleet.csv (each vehicle's initial node). See docs/protocol.md, "The
    /// city, exported". The report is printed as usual; the files written
    /// are listed on stderr.
    #[arg(long, value_name = "DIR")]
    export: Option<std::path::PathBuf>,
}

/// Loads the city, writes the export if asked, and prints its report on
/// stdout.
pub fn run(args: &NetworkArgs) -> anyhow::Result<()> {
    // A directory that cannot be made fails before the city is loaded.
    if let Some(dir) = &args.export {
        export::prepare_dir(dir)?;
    }
    let city = args.scenario.load()?;
    let seed = args.seed.unwrap_or(city.scenario.seeds[0]);
    let report = NetworkReport::new(&city, seed);
    if let Some(dir) = &args.export {
        let written = export::write(dir, &Export::new(&city, &report, seed))?;
        for path in written {
            eprintln!("wrote {}", path.display());
        }
    }
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print!("{}", report.to_text());
    }
    Ok(())
}
