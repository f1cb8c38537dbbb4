//! `amod-coverage`: the lower-layer region node of one region.

use clap::Parser;

fn main() -> std::process::ExitCode {
    let args = amod_coverage::Args::parse();
    amod_node::node_main(
        args.node.clone(),
        |setup| args.config(setup),
        |config, node| async move {
            let stats = amod_coverage::run(node.session, node.city, config, node.shutdown).await?;
            tracing::info!(?stats, "stopped");
            Ok(())
        },
    )
}
