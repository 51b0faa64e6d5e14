//! Router and device configurations, generated from a [`Deployment`].
//!
//! zenoh 1.x reads its access control once, when a router starts, and
//! matches certificate CNs exactly, so every home's rules are written out
//! here, naming the home id: the cloud router gets one subject per home and
//! per family member, each limited to `homeseek/<its home>/…`; each gateway
//! router gets one subject per device of its home, limited to that device's
//! own keys, and one for the cloud, limited to the keys that cross.
//!
//! Every function returns the configuration as JSON (which zenoh reads as
//! JSON5); [`to_json5`] adds the header comment.

use serde_json::{json, Value};

use crate::model::{
    device_cn, member_cn, Deployment, Device, Home, Member, Role, TlsPaths, CLOUD_CN,
};

/// Every message kind zenoh's access control knows.
pub const ALL_MESSAGES: [&str; 9] = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
];

/// The certificate files a configuration names, in `dir`.
fn tls_files(dir: &str) -> (String, String, String) {
    let dir = dir.trim_end_matches('/');
    (
        format!("{dir}/ca.pem"),
        format!("{dir}/cert.pem"),
        format!("{dir}/key.pem"),
    )
}

struct Rules {
    rules: Vec<Value>,
}

impl Rules {
    fn new() -> Self {
        Self { rules: Vec::new() }
    }

    /// Adds a rule (skipped when it names no key) and returns its id.
    fn add(
        &mut self,
        id: String,
        messages: &[&str],
        flows: &[&str],
        permission: &str,
        keys: Vec<String>,
    ) -> Option<String> {
        if keys.is_empty() {
            return None;
        }
        self.rules.push(json!({
            "id": id,
            "messages": messages,
            "flows": flows,
            "permission": permission,
            "key_exprs": keys,
        }));
        Some(id)
    }
}

/// What one device may send its router (ingress), by message kind; what the
/// router sends it is limited to its home (egress), and is only ever what
/// its own allowed declarations and queries asked for.
fn device_ingress(home: &str, d: &Device) -> Vec<(&'static [&'static str], Vec<String>)> {
    let k = |rest: &str| format!("homeseek/{home}/{rest}");
    let mut put = Vec::new();
    let mut serve = Vec::new();
    let mut token = Vec::new();
    let mut subscribe = Vec::new();
    let mut query = Vec::new();
    let mut watch = Vec::new();
    let edge_like = |n: &str,
                     put: &mut Vec<String>,
                     serve: &mut Vec<String>,
                     token: &mut Vec<String>,
                     subscribe: &mut Vec<String>,
                     query: &mut Vec<String>| {
        put.extend([
            k(&format!("edge/{n}/event")),
            k(&format!("edge/{n}/status")),
            k(&format!("edge/{n}/feedback/ack")),
        ]);
        serve.extend([
            k(&format!("edge/{n}/roo/*")),
            k(&format!("edge/{n}/image/*")),
            k(&format!("edge/{n}/status")),
        ]);
        token.push(k(&format!("nodes/edge/{n}")));
        subscribe.extend([
            k(&format!("edge/{n}/feedback")),
            k(&format!("store/ack/{n}")),
        ]);
        query.extend([
            k(&format!("store/events/{n}")),
            k(&format!("store/crops/{n}")),
            // The models the cloud trains for it, announced and fetched.
            k(&format!("cloud/models/{n}")),
        ]);
        subscribe.push(k(&format!("cloud/model-ready/{n}")));
    };
    match d.role {
        Role::Gateway => unreachable!("the gateway may do everything in its home"),
        Role::Edge => {
            edge_like(
                &d.name,
                &mut put,
                &mut serve,
                &mut token,
                &mut subscribe,
                &mut query,
            );
            watch.extend([k("nodes/gateway/*"), k("cloud/workers/*")]);
        }
        Role::Agent => {
            for a in &d.agents {
                edge_like(
                    a,
                    &mut put,
                    &mut serve,
                    &mut token,
                    &mut subscribe,
                    &mut query,
                );
                put.extend([
                    k(&format!("agents/{a}/progress")),
                    k(&format!("search/*/poim/{a}")),
                    k(&format!("search/*/orm/{a}")),
                    k(&format!("search/*/leave/{a}")),
                    k(&format!("search/*/pose/{a}")),
                    k(&format!("search/*/belief/{a}")),
                    // Its onboard reader's TagReads.
                    k(&format!("agents/{a}/rfid")),
                ]);
                serve.extend([
                    k(&format!("agents/{a}/caps")),
                    k(&format!("agents/{a}/search")),
                ]);
                token.extend([k(&format!("agents/{a}")), k(&format!("nodes/agent/{a}"))]);
                subscribe.extend([
                    k(&format!("agents/{a}/rfid")),
                    // A robot obeys its own e-stop and the home's.
                    k(&format!("agents/{a}/estop")),
                ]);
            }
            subscribe.extend([
                k("search/*/poim/*"),
                k("search/*/orm/*"),
                k("search/*/leave/*"),
                k("search/*/pose/*"),
                k("search/*/cancel"),
                k("estop"),
            ]);
            query.extend([k("search/*/looks"), k("agents/*/caps")]);
            watch.extend([k("nodes/**"), k("agents/*"), k("search/*/owner")]);
        }
        Role::Household => {
            // `homeseek search` runs the tier manager in the household's
            // own process: it asks the agents, follows them, serves the
            // search's log and cancels it. It may not publish `notify`,
            // which crosses to the cloud (only the gateway may).
            query.extend([
                k("objects/**"),
                k("store/stats"),
                k("store/roo/*/*"),
                k("store/tags"),
                k("edge/*/roo/*"),
                k("edge/*/image/*"),
                k("edge/*/status"),
                k("agents/*/caps"),
                k("agents/*/search"),
                k("search/*"),
                k("search/*/looks"),
            ]);
            put.extend([
                k("objects/*/feedback"),
                k("search/*/cancel"),
                k("search/*/progress"),
                // A person stops a robot, or every robot of the home.
                k("agents/*/estop"),
                k("estop"),
            ]);
            serve.push(k("search/*/looks"));
            token.extend([k("search/*/owner"), k("nodes/tool/*")]);
            subscribe.extend([
                k("notify"),
                k("search/*/progress"),
                k("search/*/cancel"),
                k("search/*/orm/*"),
                k("search/*/pose/*"),
                k("search/*/belief/*"),
                k("agents/*/progress"),
            ]);
            watch.extend([k("nodes/**"), k("agents/*"), k("search/*/owner")]);
        }
    }
    vec![
        (&["put"], put),
        (&["declare_queryable", "reply"], serve),
        (&["liveliness_token"], token),
        (&["declare_subscriber"], subscribe),
        (&["query"], query),
        (
            &["liveliness_query", "declare_liveliness_subscriber"],
            watch,
        ),
    ]
}

/// The keys of a home that cross to the cloud, as the cloud may ask for them
/// (ingress queries) and as the home's queryables that serve them are
/// declared (egress). Full-scene images never cross; crops cross only as the
/// gateway's copies (`store/roo`), which its code checks are crops.
fn crossing(home: &str) -> (Vec<String>, Vec<String>) {
    let k = |rest: &str| format!("homeseek/{home}/{rest}");
    (
        vec![
            k("objects/*"),
            k("objects/*/history"),
            k("store/roo/*/*"),
            k("family/search/*"),
        ],
        vec![k("objects/**"), k("store/roo/*/*"), k("family/search/*")],
    )
}

fn access_control(rules: Rules, subjects: Vec<Value>, policies: Vec<Value>) -> Value {
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules.rules,
        "subjects": subjects,
        "policies": policies,
    })
}

/// The home gateway's router: listens for the home's devices on mutual TLS
/// (its server certificate `listen-cert.pem`, from the home's own CA),
/// dials the cloud router with the home's certificate (`cert.pem`, from the
/// deployment's CA; CN the home id), and lets each device and the cloud do
/// only what its role allows. Its `ca.pem` holds both CAs.
pub fn gateway_router(d: &Deployment, h: &Home, tls_dir: &str) -> Value {
    let (ca, cert, key) = tls_files(tls_dir);
    let listen_cert = format!("{}/listen-cert.pem", tls_dir.trim_end_matches('/'));
    let home = &h.id;
    let mut rules = Rules::new();
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    for dev in &h.devices {
        let cn = device_cn(home, dev);
        let sid = format!("{}-{}", dev.role.as_str(), dev.name);
        subjects.push(json!({ "id": sid, "link_protocols": ["tls"], "cert_common_names": [cn] }));
        let mut ids = Vec::new();
        if dev.role == Role::Gateway {
            ids.extend(rules.add(
                format!("{sid}-all"),
                &ALL_MESSAGES,
                &["ingress", "egress"],
                "allow",
                vec![format!("homeseek/{home}/**")],
            ));
        } else {
            for (i, (messages, keys)) in device_ingress(home, dev).into_iter().enumerate() {
                ids.extend(rules.add(
                    format!("{sid}-in-{i}"),
                    messages,
                    &["ingress"],
                    "allow",
                    keys,
                ));
            }
            ids.extend(rules.add(
                format!("{sid}-out"),
                &ALL_MESSAGES,
                &["egress"],
                "allow",
                vec![format!("homeseek/{home}/**")],
            ));
        }
        policies.push(json!({ "id": sid, "rules": ids, "subjects": [sid] }));
    }
    // The cloud.
    let (ask, served) = crossing(home);
    let mut ids = Vec::new();
    ids.extend(rules.add(
        "cloud-deny-scene-images".into(),
        &ALL_MESSAGES,
        &["ingress", "egress"],
        "deny",
        vec![format!("homeseek/{home}/edge/*/image/**")],
    ));
    ids.extend(rules.add(
        "cloud-own-keys".into(),
        &ALL_MESSAGES,
        &["ingress", "egress"],
        "allow",
        vec![format!("homeseek/{home}/cloud/**")],
    ));
    ids.extend(rules.add(
        "cloud-get-in".into(),
        &["query"],
        &["ingress"],
        "allow",
        ask,
    ));
    ids.extend(rules.add(
        "cloud-get-out".into(),
        &["declare_queryable", "reply"],
        &["egress"],
        "allow",
        served,
    ));
    ids.extend(rules.add(
        "cloud-notify-in".into(),
        &["declare_subscriber"],
        &["ingress"],
        "allow",
        vec![format!("homeseek/{home}/notify")],
    ));
    ids.extend(rules.add(
        "cloud-notify-out".into(),
        &["put"],
        &["egress"],
        "allow",
        vec![format!("homeseek/{home}/notify")],
    ));
    subjects
        .push(json!({ "id": "cloud", "link_protocols": ["tls"], "cert_common_names": [CLOUD_CN] }));
    policies.push(json!({ "id": "cloud", "rules": ids, "subjects": ["cloud"] }));

    json!({
        "mode": "router",
        "metadata": { "name": format!("homeseek-gateway-{home}"), "location": "home" },
        "listen": { "endpoints": [format!("tls/{}:{}", h.lan_bind, h.lan_port)] },
        "connect": {
            "endpoints": [format!("tls/{}:{}", d.cloud.host, d.cloud.tls_port)],
            "timeout_ms": -1,
            "exit_on_failure": false,
            "retry": { "period_init_ms": 500, "period_max_ms": 4000, "period_increase_factor": 2 },
        },
        "scouting": { "multicast": { "enabled": false }, "gossip": { "enabled": false } },
        "timestamping": { "enabled": true, "drop_future_timestamp": false },
        "access_control": access_control(rules, subjects, policies),
        "transport": { "link": { "tls": {
            "root_ca_certificate": ca,
            "listen_certificate": listen_cert,
            "listen_private_key": key,
            "connect_certificate": cert,
            "connect_private_key": key,
            "enable_mtls": true,
            "verify_name_on_connect": true,
            "close_link_on_expiration": true,
        } } },
    })
}

/// The cloud host's router: mutual TLS for the gateways and family members,
/// loopback TCP for the cloud's own services; each home's link carries only
/// `homeseek/<that home>/…`, each family member only what it may ask of its
/// own home.
pub fn cloud_router(d: &Deployment, tls_dir: &str) -> Value {
    let (ca, cert, key) = tls_files(tls_dir);
    let mut rules = Rules::new();
    let mut subjects = vec![json!({ "id": "services", "link_protocols": ["tcp"] })];
    let mut policies = Vec::new();
    // The services: their own keys of every home, and gets of what crosses.
    let mut ids = Vec::new();
    ids.extend(rules.add(
        "services-own-keys".into(),
        &ALL_MESSAGES,
        &["ingress", "egress"],
        "allow",
        vec!["homeseek/*/cloud/**".into()],
    ));
    let (ask, served) = crossing("*");
    let ask: Vec<String> = ask
        .into_iter()
        .filter(|k| !k.contains("/family/"))
        .collect();
    let served: Vec<String> = served
        .into_iter()
        .filter(|k| !k.contains("/family/"))
        .collect();
    ids.extend(rules.add(
        "services-get-in".into(),
        &["query"],
        &["ingress"],
        "allow",
        ask,
    ));
    ids.extend(rules.add(
        "services-get-out".into(),
        &["declare_queryable", "reply"],
        &["egress"],
        "allow",
        served,
    ));
    policies.push(json!({ "id": "services", "rules": ids, "subjects": ["services"] }));
    for h in &d.homes {
        let home = &h.id;
        let sid = format!("home-{home}");
        subjects.push(json!({ "id": sid, "link_protocols": ["tls"], "cert_common_names": [home] }));
        let id = rules.add(
            format!("{sid}-own"),
            &ALL_MESSAGES,
            &["ingress", "egress"],
            "allow",
            vec![format!("homeseek/{home}/**")],
        );
        policies.push(json!({ "id": sid, "rules": [id], "subjects": [sid] }));
        if h.family.is_empty() {
            continue;
        }
        let fid = format!("family-{home}");
        let (ask, served) = crossing(home);
        let notify = format!("homeseek/{home}/notify");
        let mut ids = Vec::new();
        ids.extend(rules.add(
            format!("{fid}-get-in"),
            &["query"],
            &["ingress"],
            "allow",
            ask,
        ));
        ids.extend(rules.add(
            format!("{fid}-get-out"),
            &["declare_queryable", "reply"],
            &["egress"],
            "allow",
            served,
        ));
        ids.extend(rules.add(
            format!("{fid}-notify-in"),
            &["declare_subscriber"],
            &["ingress"],
            "allow",
            vec![notify.clone()],
        ));
        ids.extend(rules.add(
            format!("{fid}-notify-out"),
            &["put"],
            &["egress"],
            "allow",
            vec![notify],
        ));
        let cns: Vec<String> = h.family.iter().map(|m| member_cn(home, &m.name)).collect();
        subjects.push(json!({ "id": fid, "link_protocols": ["tls"], "cert_common_names": cns }));
        policies.push(json!({ "id": fid, "rules": ids, "subjects": [fid] }));
    }
    json!({
        "mode": "router",
        "metadata": { "name": "homeseek-cloud", "location": "cloud" },
        "listen": { "endpoints": [
            format!("tls/0.0.0.0:{}", d.cloud.tls_port),
            format!("tcp/127.0.0.1:{}", d.cloud.services_port),
        ] },
        "connect": { "endpoints": [] },
        "scouting": { "multicast": { "enabled": false }, "gossip": { "enabled": false } },
        "timestamping": { "enabled": true, "drop_future_timestamp": false },
        "access_control": access_control(rules, subjects, policies),
        "transport": { "link": { "tls": {
            "root_ca_certificate": ca,
            "listen_certificate": cert,
            "listen_private_key": key,
            "enable_mtls": true,
            "close_link_on_expiration": true,
        } } },
    })
}

fn tls_client(endpoint: String, tls_dir: &str) -> Value {
    let (ca, cert, key) = tls_files(tls_dir);
    json!({
        "mode": "client",
        "connect": { "endpoints": [endpoint], "timeout_ms": 10000, "exit_on_failure": true },
        "scouting": { "multicast": { "enabled": false }, "gossip": { "enabled": false } },
        "transport": { "link": { "tls": {
            "root_ca_certificate": ca,
            "connect_certificate": cert,
            "connect_private_key": key,
            "enable_mtls": true,
            "verify_name_on_connect": true,
            "close_link_on_expiration": true,
        } } },
    })
}

/// A device of the home: a client of the gateway's router, with its own
/// certificate.
pub fn device_client(h: &Home, _dev: &Device, tls_dir: &str) -> Value {
    tls_client(format!("tls/{}:{}", h.gateway_host, h.lan_port), tls_dir)
}

/// A family member's client: of the cloud router, with its own certificate.
pub fn member_client(d: &Deployment, _h: &Home, _m: &Member, tls_dir: &str) -> Value {
    tls_client(
        format!("tls/{}:{}", d.cloud.host, d.cloud.tls_port),
        tls_dir,
    )
}

/// A cloud service on the cloud host: loopback TCP to its router.
pub fn cloud_service(d: &Deployment) -> Value {
    json!({
        "mode": "client",
        "connect": { "endpoints": [format!("tcp/127.0.0.1:{}", d.cloud.services_port)], "timeout_ms": 10000, "exit_on_failure": true },
        "scouting": { "multicast": { "enabled": false }, "gossip": { "enabled": false } },
    })
}

/// Where a bundle's configuration says its certificate files are: for
/// [`TlsPaths::Installed`], `/etc/homeseek/tls/<the bundle's last folder>`
/// (`router`, `gateway`, a device's or member's name); for
/// [`TlsPaths::InPlace`], the bundle's folder under `plan_dir`.
pub fn tls_dir(d: &Deployment, plan_dir: &str, bundle: &str) -> String {
    match d.tls_paths {
        TlsPaths::InPlace => format!("{}/{bundle}", plan_dir.trim_end_matches('/')),
        TlsPaths::Installed => format!(
            "/etc/homeseek/tls/{}",
            bundle.rsplit('/').next().unwrap_or(bundle)
        ),
    }
}

/// The gateway's family file (`homeseek gateway --family`): the home's
/// members and their search tokens.
pub fn family_file(h: &Home) -> String {
    let members: Vec<Value> = h
        .family
        .iter()
        .map(|m| json!({ "name": m.name, "token": m.token }))
        .collect();
    let mut s = serde_json::to_string_pretty(&json!({ "v": 1, "home": h.id, "members": members }))
        .expect("serialises");
    s.push('\n');
    s
}

/// One file of a deployment's bundles, as text.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BundleFile {
    /// Its path under the plan's folder.
    pub path: String,
    pub text: String,
    /// Kept from other users (mode 0600): it holds a secret.
    pub secret: bool,
}

/// Every configuration and secret file the plan gives (certificates are
/// issued once, by the commands that add their holders, not here):
/// `plan_dir` is the plan's folder, named only by [`TlsPaths::InPlace`]
/// configurations.
pub fn bundle_files(d: &Deployment, plan_dir: &str) -> Vec<BundleFile> {
    let file = |path: String, text: String| BundleFile {
        path,
        text,
        secret: false,
    };
    let mut out = Vec::new();
    let homes = if d.homes.is_empty() {
        "none yet".to_owned()
    } else {
        d.homes
            .iter()
            .map(|h| h.id.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    out.push(file(
        "cloud/router/router.json5".into(),
        to_json5(
            &format!(
                "homeseek cloud router, generated by `homeseek deploy` from deployment.json: do not edit.\n\
Run: homeseek router --config router.json5\nHomes: {homes}"
            ),
            &cloud_router(d, &tls_dir(d, plan_dir, "cloud/router")),
        ),
    ));
    out.push(file(
        "cloud/service/client.json5".into(),
        to_json5(
            "a homeseek cloud service's session: loopback TCP to the cloud router.",
            &cloud_service(d),
        ),
    ));
    for h in &d.homes {
        let rel = format!("homes/{}/router", h.id);
        out.push(file(
            format!("{rel}/router.json5"),
            to_json5(
                &format!(
                    "home {} gateway router, generated by `homeseek deploy` from deployment.json: do not edit.\n\
Run: homeseek router --config router.json5\nDevices: {}",
                    h.id,
                    h.devices.iter().map(|x| device_cn(&h.id, x)).collect::<Vec<_>>().join(", ")
                ),
                &gateway_router(d, h, &tls_dir(d, plan_dir, &rel)),
            ),
        ));
        for dev in &h.devices {
            let rel = format!("homes/{}/devices/{}", h.id, dev.name);
            out.push(file(
                format!("{rel}/client.json5"),
                to_json5(
                    &format!(
                        "{} device {} of home {}: homeseek --home {} --config client.json5 …",
                        dev.role.as_str(),
                        dev.name,
                        h.id,
                        h.id
                    ),
                    &device_client(h, dev, &tls_dir(d, plan_dir, &rel)),
                ),
            ));
            if dev.role == Role::Gateway {
                out.push(BundleFile {
                    path: format!("{rel}/family.json"),
                    text: family_file(h),
                    secret: true,
                });
            }
        }
        for m in &h.family {
            let rel = format!("homes/{}/family/{}", h.id, m.name);
            out.push(file(
                format!("{rel}/client.json5"),
                to_json5(
                    &format!(
                        "family member {} of home {}, through the cloud:\n\
homeseek --home {} --config client.json5 search <thing> --as-member {} --token-file token",
                        m.name, h.id, h.id, m.name
                    ),
                    &member_client(d, h, m, &tls_dir(d, plan_dir, &rel)),
                ),
            ));
            out.push(BundleFile {
                path: format!("{rel}/token"),
                text: format!("{}\n", m.token),
                secret: true,
            });
        }
    }
    out
}

/// A configuration as a JSON5 file: `header` as `//` comments, then the JSON.
pub fn to_json5(header: &str, config: &Value) -> String {
    let mut out = String::new();
    for line in header.lines() {
        out.push_str("// ");
        out.push_str(line);
        out.push('\n');
    }
    out.push_str(&serde_json::to_string_pretty(config).expect("a configuration serialises"));
    out.push('\n');
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{test_plan, Device};

    /// Two homes, each with its gateway and a desk camera.
    fn plan() -> Deployment {
        let mut d = test_plan(&["h-aaaa", "h-bbbb"]);
        for h in &mut d.homes {
            h.devices.push(Device {
                name: "desk".into(),
                role: Role::Edge,
                agents: vec![],
            });
        }
        d.validate().unwrap();
        d
    }

    fn keys_of(config: &Value, policy: &str) -> Vec<String> {
        let acl = &config["access_control"];
        let p = acl["policies"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["id"] == policy)
            .unwrap();
        let mut keys = Vec::new();
        for r in p["rules"].as_array().unwrap() {
            let rule = acl["rules"]
                .as_array()
                .unwrap()
                .iter()
                .find(|x| x["id"] == *r)
                .unwrap();
            for k in rule["key_exprs"].as_array().unwrap() {
                keys.push(k.as_str().unwrap().to_owned());
            }
        }
        keys
    }

    #[test]
    fn every_cloud_rule_names_one_home() {
        let d = plan();
        let c = cloud_router(&d, "/etc/homeseek/tls");
        for h in ["h-aaaa", "h-bbbb"] {
            let keys = keys_of(&c, &format!("home-{h}"));
            assert_eq!(keys, vec![format!("homeseek/{h}/**")]);
        }
        // Only the services (loopback) use a home wildcard, and only for
        // their own keys and the gets of what crosses.
        for k in keys_of(&c, "services") {
            assert!(k.starts_with("homeseek/*/"), "{k}");
            assert!(!k.contains("image") && !k.contains("family"), "{k}");
        }
    }

    #[test]
    fn an_edge_may_publish_only_its_own_keys() {
        let d = plan();
        let g = gateway_router(&d, &d.homes[0], "/etc/homeseek/tls");
        for k in keys_of(&g, "edge-desk") {
            assert!(k.starts_with("homeseek/h-aaaa/"), "{k}");
            assert!(!k.contains("h-bbbb"));
        }
        let acl = &g["access_control"];
        let put = acl["rules"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["id"] == "edge-desk-in-0")
            .unwrap();
        assert_eq!(put["messages"], json!(["put"]));
        for k in put["key_exprs"].as_array().unwrap() {
            assert!(
                k.as_str()
                    .unwrap()
                    .starts_with("homeseek/h-aaaa/edge/desk/"),
                "{k}"
            );
        }
    }

    #[test]
    fn the_cloud_never_gets_a_scene_or_a_write_to_the_store() {
        let d = plan();
        let g = gateway_router(&d, &d.homes[0], "/etc/homeseek/tls");
        let acl = &g["access_control"];
        let rule = |id: &str| {
            acl["rules"]
                .as_array()
                .unwrap()
                .iter()
                .find(|r| r["id"] == id)
                .unwrap()
                .clone()
        };
        assert_eq!(rule("cloud-deny-scene-images")["permission"], "deny");
        let ask: Vec<String> = rule("cloud-get-in")["key_exprs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|k| k.as_str().unwrap().to_owned())
            .collect();
        // Neither the feedback get nor a session or agent key.
        for k in &ask {
            assert!(
                !k.ends_with("/**") && !k.contains("feedback") && !k.contains("agents"),
                "{k}"
            );
        }
        let text = to_json5("test", &g);
        assert!(text.starts_with("// test\n{"));
    }
}
