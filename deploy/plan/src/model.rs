//! The deployment plan: one cloud host, its homes, each home's devices and
//! family members. Kept by the installer as `deployment.json`; every router
//! and device configuration is generated from it ([`crate::render`]).
//!
//! Read with [`Deployment::from_json`], which checks every field after
//! parsing and names the bad one.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The plan's format version.
pub const VERSION: u32 = 1;

/// The cloud router's certificate CN: the gateways' access control knows the
/// cloud by it.
pub const CLOUD_CN: &str = "homeseek-cloud";

/// A plan that cannot be used, naming the field.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("{field}: {why}")]
pub struct PlanError {
    /// The field, as a path (`homes[1].devices[0].name`).
    pub field: String,
    /// What is wrong with it.
    pub why: String,
}

impl PlanError {
    pub(crate) fn new(field: impl Into<String>, why: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            why: why.into(),
        }
    }
}

/// Where the generated configurations say the certificate files are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TlsPaths {
    /// `/etc/homeseek/tls/` on the machine the bundle is installed on.
    Installed,
    /// The bundle's own folder where `homeseek deploy` wrote it (to try a
    /// deployment on one machine, and in tests).
    InPlace,
}

/// The whole deployment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Deployment {
    pub v: u32,
    pub cloud: Cloud,
    pub tls_paths: TlsPaths,
    pub homes: Vec<Home>,
    /// Every certificate CN taken out of the rules, and when (a record; the
    /// rules are what enforce it).
    #[serde(default)]
    pub revoked: Vec<Revoked>,
}

/// The cloud host.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cloud {
    /// The DNS name the gateways dial; it is the subjectAltName of the cloud
    /// router's certificate.
    pub host: String,
    /// The mutual-TLS port the gateways and family members dial.
    pub tls_port: u16,
    /// Where the cloud's own services reach the router: loopback TCP only.
    pub services_port: u16,
}

/// One home.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Home {
    /// The generated home id: the key chunk after `homeseek/`, and the CN of
    /// the home router's certificate on the cloud router.
    pub id: String,
    /// The gateway's name on the home network, the subjectAltName its
    /// devices check.
    pub gateway_host: String,
    /// The address the gateway router binds on the home network (`0.0.0.0`:
    /// every interface; better the LAN address).
    pub lan_bind: String,
    /// The gateway router's mutual-TLS port on the home network.
    pub lan_port: u16,
    pub devices: Vec<Device>,
    #[serde(default)]
    pub family: Vec<Member>,
}

/// What a device of the home may do on its router.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Role {
    /// `homeseek gateway`: the store and the tier manager; the only identity
    /// that may serve or publish the keys that cross to the cloud.
    Gateway,
    /// A dual-camera node: its own `edge/<node>/…` keys and token only.
    Edge,
    /// A process running search agents: their own `agents/<agent>/…`, their
    /// tokens and their search-session keys only.
    Agent,
    /// A phone, tablet or laptop of the household: asks, searches, gives
    /// feedback; serves nothing.
    Household,
}

impl Role {
    /// The role's word in certificate CNs and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Gateway => "gateway",
            Role::Edge => "edge",
            Role::Agent => "agent",
            Role::Household => "household",
        }
    }

    /// Parses [`Role::as_str`]'s words.
    pub fn parse(text: &str) -> Option<Role> {
        [Role::Gateway, Role::Edge, Role::Agent, Role::Household]
            .into_iter()
            .find(|r| r.as_str() == text)
    }
}

/// One device (one process's identity) of a home.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Device {
    /// Its name in the home: for an edge, the node id it publishes as.
    pub name: String,
    pub role: Role,
    /// For [`Role::Agent`]: the agents this process runs (a `homeseek sim`
    /// runs several); empty for the other roles.
    #[serde(default)]
    pub agents: Vec<String>,
}

/// A family member who reaches the home from outside, through the cloud.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Member {
    pub name: String,
    /// The search token the home issued at enrolment (hex, 64 digits): the
    /// tier manager starts a search from outside only with it.
    pub token: String,
}

/// A certificate CN taken out of the rules.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Revoked {
    pub cn: String,
    pub stamp_s: u64,
}

/// A name usable in a key chunk and a certificate CN: 1 to 40 of `a-z`,
/// `0-9`, `-`, starting with a letter or digit.
pub fn check_name(field: &str, text: &str) -> Result<(), PlanError> {
    let ok = !text.is_empty()
        && text.len() <= 40
        && text
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-')
        && !text.starts_with('-');
    if ok {
        Ok(())
    } else {
        Err(PlanError::new(
            field,
            format!("`{text}`: give 1 to 40 of a-z, 0-9 and -, not starting with -"),
        ))
    }
}

fn check_host(field: &str, text: &str) -> Result<(), PlanError> {
    let label_ok = |l: &str| {
        !l.is_empty()
            && l.len() <= 63
            && l.chars().all(|c| c.is_ascii_alphanumeric() || c == '-')
            && !l.starts_with('-')
            && !l.ends_with('-')
    };
    if text.len() <= 253 && text.split('.').all(label_ok) {
        Ok(())
    } else {
        Err(PlanError::new(
            field,
            format!("`{text}` is not a DNS name (e.g. cloud.example.org, localhost)"),
        ))
    }
}

fn check_port(field: &str, port: u16) -> Result<(), PlanError> {
    if port == 0 {
        Err(PlanError::new(field, "give a port from 1 to 65535"))
    } else {
        Ok(())
    }
}

impl Deployment {
    /// A new plan with no homes.
    pub fn new(cloud: Cloud, tls_paths: TlsPaths) -> Result<Self, PlanError> {
        let d = Self {
            v: VERSION,
            cloud,
            tls_paths,
            homes: Vec::new(),
            revoked: Vec::new(),
        };
        d.validate()?;
        Ok(d)
    }

    /// Parses and validates a plan.
    pub fn from_json(text: &str) -> Result<Self, PlanError> {
        let d: Self = serde_json::from_str(text)
            .map_err(|e| PlanError::new("deployment.json", e.to_string()))?;
        d.validate()?;
        Ok(d)
    }

    /// The plan as the file keeps it.
    pub fn to_json(&self) -> String {
        let mut s = serde_json::to_string_pretty(self).expect("a plan always serialises");
        s.push('\n');
        s
    }

    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<(), PlanError> {
        if self.v != VERSION {
            return Err(PlanError::new(
                "v",
                format!("{} (this build reads {VERSION})", self.v),
            ));
        }
        check_host("cloud.host", &self.cloud.host)?;
        check_port("cloud.tls_port", self.cloud.tls_port)?;
        check_port("cloud.services_port", self.cloud.services_port)?;
        if self.cloud.tls_port == self.cloud.services_port {
            return Err(PlanError::new(
                "cloud.services_port",
                "must differ from cloud.tls_port",
            ));
        }
        for (i, h) in self.homes.iter().enumerate() {
            let f = |name: &str| format!("homes[{i}].{name}");
            check_name(&f("id"), &h.id)?;
            if self.homes[..i].iter().any(|o| o.id == h.id) {
                return Err(PlanError::new(
                    f("id"),
                    format!("`{}` is already a home", h.id),
                ));
            }
            if h.id == CLOUD_CN {
                return Err(PlanError::new(f("id"), "is the cloud's name"));
            }
            check_host(&f("gateway_host"), &h.gateway_host)?;
            check_port(&f("lan_port"), h.lan_port)?;
            if h.lan_bind.parse::<std::net::IpAddr>().is_err() {
                return Err(PlanError::new(
                    f("lan_bind"),
                    format!(
                        "`{}` is not an IP address (e.g. 0.0.0.0, 192.168.1.2)",
                        h.lan_bind
                    ),
                ));
            }
            let mut gateways = 0;
            for (j, d) in h.devices.iter().enumerate() {
                let g = |name: &str| format!("homes[{i}].devices[{j}].{name}");
                check_name(&g("name"), &d.name)?;
                if h.devices[..j].iter().any(|o| o.name == d.name) {
                    return Err(PlanError::new(
                        g("name"),
                        format!("`{}` is already a device of {}", d.name, h.id),
                    ));
                }
                if d.name == "router" {
                    return Err(PlanError::new(
                        g("name"),
                        "`router` is the home router's bundle; give the device another name",
                    ));
                }
                gateways += usize::from(d.role == Role::Gateway);
                match d.role {
                    Role::Agent if d.agents.is_empty() => {
                        return Err(PlanError::new(
                            g("agents"),
                            "an agent device runs at least one agent",
                        ))
                    }
                    Role::Agent => {
                        for (k, a) in d.agents.iter().enumerate() {
                            check_name(&format!("{}[{k}]", g("agents")), a)?;
                        }
                    }
                    _ if !d.agents.is_empty() => {
                        return Err(PlanError::new(g("agents"), "only agent devices run agents"))
                    }
                    _ => {}
                }
            }
            if gateways != 1 {
                return Err(PlanError::new(
                    f("devices"),
                    format!(
                        "a home has exactly one gateway device, {} has {gateways}",
                        h.id
                    ),
                ));
            }
            for (j, m) in h.family.iter().enumerate() {
                let g = |name: &str| format!("homes[{i}].family[{j}].{name}");
                check_name(&g("name"), &m.name)?;
                if h.family[..j].iter().any(|o| o.name == m.name) {
                    return Err(PlanError::new(
                        g("name"),
                        format!("`{}` is already a family member of {}", m.name, h.id),
                    ));
                }
                if m.token.len() != 64 || !m.token.chars().all(|c| c.is_ascii_hexdigit()) {
                    return Err(PlanError::new(g("token"), "give 64 hex digits"));
                }
            }
        }
        // A revoked certificate still chains to the CA: its CN may never be
        // named by a rule again, or the old certificate would work again.
        for (i, h) in self.homes.iter().enumerate() {
            let mut cns = vec![(format!("homes[{i}].id"), h.id.clone())];
            for (j, d) in h.devices.iter().enumerate() {
                cns.push((format!("homes[{i}].devices[{j}].name"), device_cn(&h.id, d)));
            }
            for (j, m) in h.family.iter().enumerate() {
                cns.push((
                    format!("homes[{i}].family[{j}].name"),
                    member_cn(&h.id, &m.name),
                ));
            }
            for (field, cn) in cns {
                if self.revoked.iter().any(|r| r.cn == cn) {
                    return Err(PlanError::new(
                        field,
                        format!("`{cn}` was revoked, and its certificate still chains to the CA: give another name"),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The home with this id.
    pub fn home(&self, id: &str) -> Option<&Home> {
        self.homes.iter().find(|h| h.id == id)
    }

    /// The home with this id, to change.
    pub fn home_mut(&mut self, id: &str) -> Option<&mut Home> {
        self.homes.iter_mut().find(|h| h.id == id)
    }
}

impl Home {
    /// The home's gateway device.
    pub fn gateway(&self) -> &Device {
        self.devices
            .iter()
            .find(|d| d.role == Role::Gateway)
            .expect("a validated home has a gateway device")
    }
}

/// The CN of a device's certificate: `<home>.<role>.<name>` (a name has no
/// dots, so the CN names one device of one home).
pub fn device_cn(home: &str, device: &Device) -> String {
    format!("{home}.{}.{}", device.role.as_str(), device.name)
}

/// The CN of a family member's certificate: `<home>.family.<name>`.
pub fn member_cn(home: &str, member: &str) -> String {
    format!("{home}.family.{member}")
}

/// A plan for tests: a cloud at cloud.example.org and, for each id, a
/// home whose only device is its gateway.
#[cfg(test)]
pub(crate) fn test_plan(homes: &[&str]) -> Deployment {
    let mut d = Deployment::new(
        Cloud {
            host: "cloud.example.org".into(),
            tls_port: 7448,
            services_port: 7447,
        },
        TlsPaths::Installed,
    )
    .unwrap();
    for id in homes {
        d.homes.push(Home {
            id: (*id).into(),
            gateway_host: "gateway.local".into(),
            lan_bind: "0.0.0.0".into(),
            lan_port: 7447,
            devices: vec![Device {
                name: "gateway".into(),
                role: Role::Gateway,
                agents: vec![],
            }],
            family: vec![],
        });
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan() -> Deployment {
        test_plan(&["h-1a2b"])
    }

    #[test]
    fn a_good_plan_round_trips() {
        let d = plan();
        d.validate().unwrap();
        assert_eq!(Deployment::from_json(&d.to_json()).unwrap(), d);
    }

    #[test]
    fn each_bad_field_is_named() {
        let mut d = plan();
        d.homes[0].id = "H.1".into();
        assert_eq!(d.validate().unwrap_err().field, "homes[0].id");
        let mut d = plan();
        d.homes[0].devices.push(Device {
            name: "gateway".into(),
            role: Role::Edge,
            agents: vec![],
        });
        assert_eq!(d.validate().unwrap_err().field, "homes[0].devices[1].name");
        let mut d = plan();
        d.homes[0].devices[0].role = Role::Edge;
        assert!(d
            .validate()
            .unwrap_err()
            .why
            .contains("exactly one gateway"));
        let mut d = plan();
        d.homes[0].devices.push(Device {
            name: "sim".into(),
            role: Role::Agent,
            agents: vec![],
        });
        assert_eq!(
            d.validate().unwrap_err().field,
            "homes[0].devices[1].agents"
        );
        let mut d = plan();
        d.homes[0].family.push(Member {
            name: "ann".into(),
            token: "zz".into(),
        });
        assert_eq!(d.validate().unwrap_err().field, "homes[0].family[0].token");
        let mut d = plan();
        d.cloud.host = "cloud..org".into();
        assert_eq!(d.validate().unwrap_err().field, "cloud.host");
        let mut d = plan();
        d.homes.push(d.homes[0].clone());
        assert_eq!(d.validate().unwrap_err().field, "homes[1].id");
        assert!(Deployment::from_json("{\"v\": 1, \"x\": 2}").is_err());
        // A revoked name is never given again.
        let mut d = plan();
        d.revoked.push(Revoked {
            cn: "h-1a2b.gateway.gateway".into(),
            stamp_s: 1,
        });
        let e = d.validate().unwrap_err();
        assert_eq!(e.field, "homes[0].devices[0].name");
        assert!(e.why.contains("revoked"), "{e}");
    }
}
