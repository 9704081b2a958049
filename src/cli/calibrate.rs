//! `rodshape calibrate`: tare, stiffness identification, checks (see the identification issue).

use clap::Args;

#[derive(Args, Debug)]
pub struct CalibrateArgs {}

pub fn run(_args: CalibrateArgs) -> anyhow::Result<()> {
    anyhow::bail!("rodshape calibrate is not implemented yet")
}
