//! Simulated devices that speak the real protocols, so the real drivers
//! are tested against them and simulated agents drive them through the same
//! code path: an EVI-D100 PTZ head answering VISCA ([`ptz`]), the picture
//! of a camera on that head as an MJPEG stream over HTTP ([`stream`]), a
//! UHF reader answering LLRP ([`rfid`]), and a robot's camera rendered on
//! request for a robot simulated in another process ([`render`]).

pub mod ptz;
pub mod render;
pub mod rfid;
pub mod stream;
