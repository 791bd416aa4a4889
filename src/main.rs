use clap::Parser;

fn main() {
    let cli = rinsw::cli::Cli::parse();
    // Streaming inference is a chain of tiny matrix products: one thread is ~6x faster per
    // step than two here. Training keeps rayon's default. Set before candle starts rayon.
    let training = matches!(
        cli.command,
        rinsw::cli::Command::Train(_) | rinsw::cli::Command::Loio(_)
    );
    if !training && std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    if let Err(e) = rinsw::cli::main(cli) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
