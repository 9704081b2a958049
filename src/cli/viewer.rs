//! `rodshape run --viewer`: starts the live viewer and says where it is.

use anyhow::Context;
use rodshape::Rod;
use rodshape::daemon::DaemonConfig;
use rodshape::viewer::{Viewer, ViewerInfo};

/// Binds the viewer before the sensor opens, so a taken port fails the run at once.
pub fn start(address: &str, rod: &Rod, source: &str, config: &DaemonConfig) -> anyhow::Result<Viewer> {
    let max_segments = config.front.iter().map(|m| m.segments).max().unwrap_or(1);
    let info = ViewerInfo {
        rod_length: rod.length,
        source: source.to_owned(),
        budget_ns: config.budget_ns,
    };
    let viewer = Viewer::start(address, info, max_segments + 1).context("--viewer")?;
    let bound = viewer.address();
    if !bound.ip().is_loopback() {
        eprintln!("rodshape: warning: the viewer is reachable from other machines on {bound} (no authentication)");
    }
    eprintln!("rodshape: viewer on http://{bound}/");
    Ok(viewer)
}
