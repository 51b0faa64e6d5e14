//! RFID for the homeseek search agents (the dissertation's section 5.3.4,
//! a UHF reader on the robot): the standard reader protocol LLRP
//! ([`llrp`]) and a client that runs an inventory and reads tag reports
//! ([`client`]). The simulated reader the client is tested against, and
//! that simulated agents use through the same code path, lives in
//! `homeseek-sim` (`devices::rfid`).

#![warn(missing_docs)]

pub mod client;
pub mod llrp;
