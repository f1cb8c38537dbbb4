//! `amod-deepc`: the upper-layer node as a separate process.

use clap::Parser;

fn main() -> std::process::ExitCode {
    let args = amod_deepc::Args::parse();
    amod_node::node_main(
        args.node.clone(),
        |setup| args.config(setup),
        |config, node| async move {
            let output = amod_deepc::run(node.session, config, node.shutdown).await?;
            // Like the other nodes: what it did and what it refused.
            tracing::info!(
                plans = output.plans,
                steps_lost = output.steps_lost,
                fallbacks = output.fallbacks,
                rejected = ?output.rejected,
                "stopped"
            );
            Ok(())
        },
    )
}
