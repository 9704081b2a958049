//! Force/torque sensor streams: wire protocols (sans-I/O codecs), the serial
//! reader, and the mounting of sensor readings onto the rod base.
