//! `amod-sim network`: a scenario's city, regions and demand, as text or JSON.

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
}

/// Loads the city and prints its report on stdout.
pub fn run(args: &NetworkArgs) -> anyhow::Result<()> {
    let city = args.scenario.load()?;
    let seed = args.seed.unwrap_or(city.scenario.seeds[0]);
    let report = NetworkReport::new(&city, seed);
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print!("{}", report.to_text());
    }
    Ok(())
}
