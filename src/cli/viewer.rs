//! `rodshape run --viewer`: starts the live viewer and says where it is.

use anyhow::Context;
use rodshape::Rod;
use rodshape::daemon::DaemonConfig;
use rodshape::viewer::{Viewer, ViewerAddress, ViewerInfo, ViewerToken};

/// `--viewer-token`, checked as it is parsed.
pub fn parse_token(s: &str) -> Result<ViewerToken, String> {
    ViewerToken::new(s).map_err(|e| e.to_string())
}

/// Resolves the address once and binds the viewer before the sensor opens, so a bad
/// name or a taken port fails the run at once; off loopback, without `token`, one is
/// generated. Prints the URL to open (with the token).
pub fn start(
    resolved: &ViewerAddress,
    token: Option<ViewerToken>,
    rod: &Rod,
    source: &str,
    config: &DaemonConfig,
) -> anyhow::Result<Viewer> {
    let max_segments = config.front.iter().map(|m| m.segments).max().unwrap_or(1);
    let info = ViewerInfo {
        rod_length: rod.length,
        source: source.to_owned(),
        budget_ns: config.budget_ns,
    };
    let viewer = Viewer::start_with_token(resolved, token, info, max_segments + 1).context("--viewer")?;
    let bound = viewer.address();
    if rodshape::viewer::token_required(&bound) {
        let how = if viewer.token_generated() {
            "a token generated for this run (--viewer-token TOKEN chooses it)"
        } else {
            "the token of --viewer-token"
        };
        eprintln!(
            "rodshape: the viewer is reachable from other machines on {bound}; it serves only a page opened with {how}"
        );
        if bound.ip().is_unspecified() {
            eprintln!(
                "rodshape: {} is every interface: open the URL below with this machine's name or address in its place",
                bound.ip()
            );
        }
    }
    eprintln!("rodshape: viewer on {}", viewer.url());
    Ok(viewer)
}

/// Stops the viewer and says what it served and refused (one line on stderr).
pub fn finish(viewer: Viewer) {
    let c = viewer.counts();
    drop(viewer);
    eprintln!(
        "rodshape: viewer served {} pages and {} streams; refused {} requests, timed out {}, \
         closed {} incomplete for newer ones, turned {} away (busy), closed {} streams that read nothing \
         for newer clients{}",
        c.pages,
        c.streams,
        c.refused,
        c.timed_out,
        c.evicted,
        c.busy,
        c.stale_closed,
        match c.accept_errors {
            0 => String::new(),
            n => format!(", {n} failed accepts (retried)"),
        }
    );
}
