//! Simulated devices that speak the real protocols, so the real drivers
//! are tested against them and simulated agents drive them through the same
//! code path: an EVI-D100 PTZ head answering VISCA ([`ptz`]), the picture
//! of a camera on that head as an MJPEG stream over HTTP ([`stream`]), and a
//! UHF reader answering LLRP ([`rfid`]).

pub mod ptz;
pub mod rfid;
pub mod stream;
