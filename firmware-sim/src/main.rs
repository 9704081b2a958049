//! firmware-sim: plays a force/torque sensor's firmware on a pseudo-terminal.
//! (Its protocols and scenes are built in the sensor issue.)

fn main() {
    eprintln!(
        "firmware-sim {}: not yet implemented (see the sensor issue)",
        env!("CARGO_PKG_VERSION")
    );
    std::process::exit(2);
}
