//! rodshape's integration tests: one crate, so the library and its dependencies (RustDDS,
//! the Foxglove SDK, mcap, zstd) are linked once, not once per file. Each module proves one
//! behaviour and is named for it; the helpers are plain modules beside them. Run one area
//! with a filter: `cargo test --test it daemon_` or `cargo test --test it viewer_`.

// Helpers shared by the tests below.
mod common;
mod interop;
mod uncertainty_support;
mod viewer_support;
/// The one counting allocator of this crate: it counts per thread, so tests running side by
/// side count only their own threads.
mod watched_alloc;

// The estimator against exact solutions, references and invariants.
mod actuation;
mod analytic_cases;
mod chain_cardan;
mod chain_paper;
mod convergence;
mod cosserat;
mod dynamics;
mod dynamics_estimate;
mod error_estimate;
mod gravity;
mod internal_loads;
mod invariants;
mod plan_measure;
mod single_precision;

// Hard cases: each family pushed to where the schemes must still hold or refuse.
mod hard_bad_input;
mod hard_determinism;
mod hard_extreme_params;
mod hard_large_deformation;
mod hard_long_chains;
mod hard_near_buckling;
mod hard_near_straight;

// Identification and calibration.
mod calibrate_actuation;
mod calibrate_cli;
mod calibrate_stretch;
mod identification;
mod tare_from_daemon;
mod tare_gravity;

// Uncertainty: the tangents and the covariance.
mod tangents;
mod uncertainty;
mod uncertainty_cli;
mod uncertainty_linear;

// The hot paths allocate nothing (counted by `watched_alloc`).
mod base_pose_alloc;
mod no_allocation;
mod ros2_source_alloc;
mod sensor_alloc;
mod sinks_alloc;
mod uncertainty_actuated;
mod uncertainty_alloc;

// The daemon end to end.
mod base_pose_spoofing;
mod bench_latency;
mod bench_wakeup;
mod busy_poll;
mod daemon;
mod daemon_actuation;
mod daemon_base_accel;
mod daemon_base_pose;
mod daemon_cold_start;
mod daemon_dynamics;
mod daemon_error_estimate;
mod daemon_estimating;
mod daemon_gravity;
mod daemon_pty;
mod daemon_uncertainty;
mod scene_tilt;
mod sim_actuation;
mod systemd_notify;

// Sensors: the codecs and readers over real sockets and pseudo-terminals.
mod ati_fuzz;
mod ati_roundtrip;
mod csv_sensor;
mod sensor_fuzz;
mod serial_roundtrip;

// Bad input and faults: clear errors, nothing lost, no panic.
mod bad_input;
mod faults;
mod file_safety;
mod fuzz_long;
mod recording_hostile;
mod refusals;
mod replay_memory;

// Recordings, ROS 2 and Foxglove, against independent implementations where one runs here.
mod foxglove_access;
mod foxglove_live;
mod mcap_python;
mod mcap_roundtrip;
mod ros2_actuation;
mod ros2_base_imu;
mod ros2_base_pose;
mod ros2_cli_errors;
mod ros2_interop;
mod ros2_log_flood;

// The command line.
mod cli_conventions;
mod cli_shape;
mod cli_svg;
mod cli_sweep;
mod completions_man;
mod config_file;
mod exit_codes;

// The live viewer.
mod viewer_browser;
mod viewer_cli;
mod viewer_origin;
mod viewer_slow_client;
mod viewer_slow_connections;
mod viewer_stalled_clients;
mod viewer_token;

// The documents.
mod doc_links;
