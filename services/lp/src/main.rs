//! `amod-lp`: the LP baseline node as a separate process.

use clap::Parser;

fn main() -> std::process::ExitCode {
    let args = amod_lp::Args::parse();
    amod_node::node_main(
        args.node.clone(),
        |setup| args.config(setup),
        |config, node| async move {
            let stats = amod_lp::run(node.session, node.city, config, node.shutdown).await?;
            tracing::info!(?stats, "stopped");
            Ok(())
        },
    )
}
