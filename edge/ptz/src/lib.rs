//! PTZ heads for the homeseek search agents: the VISCA protocol for Sony
//! EVI-D100-class cameras ([`visca`]), its VISCA-over-IP ([`ip`]) and serial
//! ([`serial`]) transports, and a high-level [`ViscaHead`] that moves in
//! degrees and zoom fractions. The simulated device the driver is tested
//! against, and that simulated agents drive through the same code path,
//! lives in `homeseek-sim` (`devices::ptz`).

#![warn(missing_docs)]

pub mod ip;
pub mod serial;
pub mod visca;

use crate::ip::{Link, LinkError};
use crate::visca::{
    counts_deg, decode_pan_tilt, decode_zoom, pan_counts, speed_code, tilt_counts, Command,
    Inquiry, PAN_SPEEDS_DEG_S, TILT_SPEEDS_DEG_S, ZOOM_TELE,
};

/// A PTZ head in physical units.
pub trait PtzHead {
    /// Moves to `pan_deg`, `tilt_deg` (relative to the head's home) and
    /// `zoom01` (0 widest … 1 tightest), at up to `rate_deg_s`.
    fn move_to(
        &mut self,
        pan_deg: f64,
        tilt_deg: f64,
        zoom01: f64,
        rate_deg_s: f64,
    ) -> Result<(), LinkError>;
    /// Where it is: pan and tilt in degrees, zoom as a fraction.
    fn position(&mut self) -> Result<(f64, f64, f64), LinkError>;
}

/// An EVI-D100 over a VISCA link (IP or serial).
pub struct ViscaHead<L: Link> {
    link: L,
}

impl<L: Link> ViscaHead<L> {
    /// Wraps a connected link.
    pub fn new(link: L) -> Self {
        Self { link }
    }
}

impl<L: Link> PtzHead for ViscaHead<L> {
    fn move_to(
        &mut self,
        pan_deg: f64,
        tilt_deg: f64,
        zoom01: f64,
        rate_deg_s: f64,
    ) -> Result<(), LinkError> {
        let pan = pan_counts(pan_deg)?;
        let tilt = tilt_counts(tilt_deg)?;
        if !(0.0..=1.0).contains(&zoom01) {
            return Err(visca::ViscaError::Range {
                field: "zoom01",
                value: zoom01.to_string(),
                min: "0".into(),
                max: "1".into(),
            }
            .into());
        }
        self.link.command(&Command::PanTiltAbsolute {
            pan_speed: speed_code(&PAN_SPEEDS_DEG_S, rate_deg_s),
            tilt_speed: speed_code(&TILT_SPEEDS_DEG_S, rate_deg_s),
            pan,
            tilt,
        })?;
        self.link.command(&Command::ZoomDirect {
            position: (zoom01 * f64::from(ZOOM_TELE)).round() as u16,
        })
    }

    fn position(&mut self) -> Result<(f64, f64, f64), LinkError> {
        let (p, t) = decode_pan_tilt(&self.link.inquire(Inquiry::PanTiltPosition)?)?;
        let z = decode_zoom(&self.link.inquire(Inquiry::ZoomPosition)?)?;
        Ok((
            counts_deg(p),
            counts_deg(t),
            f64::from(z) / f64::from(ZOOM_TELE),
        ))
    }
}
