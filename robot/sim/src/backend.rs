//! The simulated home as an agent's sensing backend: frames rendered from
//! the scene, RFID reads answered from where the tags are. An agent node
//! takes it through `homeseek-vision`'s [`Backend`] seam, as it would real
//! cameras and readers.

use std::sync::Arc;

use homeseek_keyexprs::agents::AgentKind;
use homeseek_search::grid::Grid;
use homeseek_vision::backend::{Backend, BackendError, EvidenceObserver, RfidSink};
use homeseek_vision::observe::{CameraObserver, Ranging};

use crate::{RfidField, SimCamera, SimHome, SimRfid};

/// The simulated home as a backend: rendered frames, simulated RFID.
pub struct SimBackend {
    /// The home.
    pub home: Arc<SimHome>,
    /// Frame size, px.
    pub frame_px: (u32, u32),
    /// The robot's RFID reader, if it has one.
    pub rfid: Option<RfidField>,
}

impl Backend for SimBackend {
    fn observer(
        &self,
        class: &str,
        kind: AgentKind,
        grid: &Grid,
        seed: u64,
        reads: RfidSink,
    ) -> Result<Box<dyn EvidenceObserver>, BackendError> {
        let look = self.home.catalogue.get(class)?.clone();
        let camera = SimCamera::new(self.home.clone(), self.frame_px.0, self.frame_px.1, seed);
        let ranging = match kind {
            AgentKind::Robot => Ranging::Depth,
            _ => Ranging::Surface,
        };
        let mut obs = CameraObserver::new(camera, &look, self.home.map.clone(), ranging)?
            .with_grid(grid.clone());
        if let (AgentKind::Robot, Some(field)) = (kind, self.rfid) {
            let mut reader = SimRfid::new(self.home.clone(), field, seed ^ 0x5EED);
            obs = obs.with_rfid(
                move |at, toward| {
                    let r = reader.round(at, toward);
                    reads(&r);
                    r
                },
                look.epc.clone(),
                field.model(),
            );
        }
        Ok(Box::new(obs))
    }
}
