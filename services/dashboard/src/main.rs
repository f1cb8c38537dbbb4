//! `amod-dashboard`: a live web page of a deployment's bus.

use clap::Parser;

fn main() -> std::process::ExitCode {
    let args = amod_dashboard::Args::parse();
    amod_node::node_main(
        args.node.clone(),
        |setup| args.config(setup),
        |config, node| async move {
            let stats = amod_dashboard::run(node.session, node.city, config, node.shutdown).await?;
            tracing::info!(?stats, "stopped");
            Ok(())
        },
    )
}
