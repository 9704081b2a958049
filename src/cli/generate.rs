//! `rodshape completions SHELL` and `rodshape man --out-dir DIR`: the shell completions
//! (clap_complete) and the man pages (clap_mangen), both generated from the clap
//! definition that parses the command line, so they cannot drift from it. The pages in
//! `docs/man/` are checked to be current by `tests/it/completions_man.rs`.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, CommandFactory, ValueEnum};

#[derive(Args, Debug)]
pub struct CompletionsArgs {
    /// The shell: bash (source it, or put it in /usr/share/bash-completion/completions/rodshape),
    /// zsh (a file `_rodshape` in a folder of $fpath) or fish (~/.config/fish/completions/rodshape.fish).
    #[arg(value_enum)]
    shell: Shell,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Shell {
    Bash,
    Zsh,
    Fish,
}

#[derive(Args, Debug)]
pub struct ManArgs {
    /// The folder to write rodshape.1 and rodshape-SUBCOMMAND.1 into (created if missing),
    /// e.g. /usr/local/share/man/man1.
    #[arg(long, value_name = "DIR")]
    out_dir: PathBuf,
}

/// Prints the completions of `args.shell` on stdout.
pub fn completions(args: &CompletionsArgs) -> anyhow::Result<()> {
    use clap_complete::shells;
    let mut cmd = super::Cli::command();
    let mut out = std::io::stdout().lock();
    match args.shell {
        Shell::Bash => clap_complete::generate(shells::Bash, &mut cmd, "rodshape", &mut out),
        Shell::Zsh => clap_complete::generate(shells::Zsh, &mut cmd, "rodshape", &mut out),
        Shell::Fish => clap_complete::generate(shells::Fish, &mut cmd, "rodshape", &mut out),
    }
    Ok(())
}

/// Writes a man page for rodshape and for each of its subcommands into `args.out_dir`.
pub fn man(args: &ManArgs) -> anyhow::Result<()> {
    std::fs::create_dir_all(&args.out_dir).with_context(|| format!("cannot create {}", args.out_dir.display()))?;
    clap_mangen::generate_to(super::Cli::command(), &args.out_dir)
        .with_context(|| format!("cannot write the man pages into {}", args.out_dir.display()))?;
    eprintln!("rodshape: man pages written into {}", args.out_dir.display());
    Ok(())
}
