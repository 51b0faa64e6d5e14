//! RFID for the homeseek search agents (the dissertation's section 5.3.4,
//! a UHF reader on the robot): the standard reader protocol LLRP
//! ([`llrp`]), a client that runs an inventory and reads tag reports
//! ([`client`]), and a simulated reader ([`sim`]) that the client is tested
//! against and that simulated agents use through the same code path.

#![warn(missing_docs)]

pub mod client;
pub mod llrp;
pub mod sim;
