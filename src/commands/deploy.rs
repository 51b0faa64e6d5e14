//! `homeseek deploy`: the installer's tool for one cloud host and its homes.
//!
//! It keeps the plan (`deployment.json`) and the private CA in a folder on
//! the admin machine, issues the certificates, writes every router and
//! device configuration from the plan ([`homeseek_deploy::render`]), and
//! prints what to copy where and which router to restart. zenoh reads access
//! control only when a router starts, so every change that adds or takes out
//! a certificate CN ends with a router restart.
//!
//! Layout of the folder (each bundle is what one machine or process gets):
//!
//! ```text
//! deployment.json               the plan
//! ca/ca.pem ca/ca-key.pem       the deployment's CA (the key never leaves this folder):
//!                               the cloud router, the home routers' cloud links, family members
//! homes/<home>/ca/              the home's own CA: its router's server certificate, its devices
//! cloud/router/                 the cloud router: router.json5, ca.pem, cert.pem, key.pem
//! cloud/service/                a cloud service's client.json5 (loopback TCP)
//! homes/<home>/router/          the home gateway's router (cert.pem to the cloud,
//!                               listen-cert.pem to the home's devices, one key)
//! homes/<home>/devices/<name>/  one device: client.json5, ca.pem, cert.pem, key.pem
//!                               (the gateway device also gets family.json)
//! homes/<home>/family/<name>/   one family member: client.json5, certificate, token
//! ```

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use homeseek_deploy::render;
use homeseek_deploy::{
    device_cn, member_cn, pki, Ca, Cloud, Deployment, Device, Home, Member, Revoked, Role,
    TlsPaths, Usage, CLOUD_CN,
};

/// The installer's commands.
#[derive(Debug, clap::Subcommand)]
pub enum DeployCmd {
    /// Start a deployment: a private CA, the plan, and the cloud router's bundle.
    Init(InitArgs),
    /// Add a home: its id (generated), its router's certificate and rules on
    /// both routers, and its gateway's bundle.
    AddHome(AddHomeArgs),
    /// Add a device to a home (a camera node, an agent process, a phone or laptop).
    AddDevice(AddDeviceArgs),
    /// Enrol a family member who reaches a home from outside, through the cloud.
    AddMember(AddMemberArgs),
    /// Take a home, a device or a family member out of the rules.
    Revoke(RevokeArgs),
    /// Make a key and a certificate request where the key is to live (the
    /// home gateway); give the request to `add-home --csr`.
    Request(RequestArgs),
    /// Write every configuration again from the plan (after editing it by hand).
    Render(DirArg),
}

#[derive(Debug, clap::Args)]
pub struct DirArg {
    /// The deployment's folder (the plan, the CA, the bundles).
    #[arg(long, value_name = "DIR")]
    pub dir: PathBuf,
}

#[derive(Debug, clap::Args)]
pub struct InitArgs {
    #[command(flatten)]
    pub dir: DirArg,
    /// The cloud host's DNS name, which the gateways dial.
    #[arg(long)]
    pub cloud_host: String,
    /// The cloud router's mutual-TLS port.
    #[arg(long, default_value_t = 7448)]
    pub tls_port: u16,
    /// The cloud router's loopback TCP port for the cloud's own services.
    #[arg(long, default_value_t = 7447)]
    pub services_port: u16,
    /// Configurations name the certificates where `homeseek deploy` wrote
    /// them, instead of /etc/homeseek/tls/<bundle>/ (to try a deployment on
    /// one machine).
    #[arg(long)]
    pub in_place: bool,
}

#[derive(Debug, clap::Args)]
pub struct AddHomeArgs {
    #[command(flatten)]
    pub dir: DirArg,
    /// The home id; generated (h- and 8 hex digits) when not given.
    #[arg(long)]
    pub id: Option<String>,
    /// The gateway's name (or IP address) on the home network.
    #[arg(long, default_value = "homeseek-gateway.local")]
    pub gateway_host: String,
    /// The address the home router binds for the home's devices.
    #[arg(long, default_value = "0.0.0.0")]
    pub lan_bind: String,
    /// The home router's mutual-TLS port.
    #[arg(long, default_value_t = 7447)]
    pub lan_port: u16,
    /// A certificate request made on the gateway (`homeseek deploy request
    /// --cn <id>`): its key never leaves the gateway. Without it, the key is
    /// made here and goes in the bundle.
    #[arg(long, value_name = "FILE", requires = "id")]
    pub csr: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct AddDeviceArgs {
    #[command(flatten)]
    pub dir: DirArg,
    #[arg(long)]
    pub home: String,
    /// edge, agent or household.
    #[arg(long)]
    pub role: String,
    /// The device's name (an edge's node id).
    #[arg(long)]
    pub name: String,
    /// For an agent process: the agents it runs (comma-separated; default
    /// its name).
    #[arg(long, value_delimiter = ',')]
    pub agents: Vec<String>,
}

#[derive(Debug, clap::Args)]
pub struct AddMemberArgs {
    #[command(flatten)]
    pub dir: DirArg,
    #[arg(long)]
    pub home: String,
    #[arg(long)]
    pub name: String,
}

#[derive(Debug, clap::Args)]
pub struct RevokeArgs {
    #[command(flatten)]
    pub dir: DirArg,
    #[arg(long)]
    pub home: String,
    /// A device of the home.
    #[arg(long, conflicts_with_all = ["member", "whole_home"])]
    pub device: Option<String>,
    /// A family member of the home.
    #[arg(long, conflicts_with = "whole_home")]
    pub member: Option<String>,
    /// The whole home: its link to the cloud, its devices, its family.
    #[arg(long)]
    pub whole_home: bool,
}

#[derive(Debug, clap::Args)]
pub struct RequestArgs {
    /// The certificate's CN (a home id).
    #[arg(long)]
    pub cn: String,
    /// Where to write key.pem (mode 0600) and request.pem.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

fn now_s() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

fn random_hex(bytes: usize) -> Result<String> {
    let mut buf = vec![0u8; bytes];
    getrandom::fill(&mut buf).map_err(|e| anyhow::anyhow!("the system's random source: {e}"))?;
    Ok(buf.iter().map(|b| format!("{b:02x}")).collect())
}

fn write(path: &Path, text: &str, secret: bool) -> Result<()> {
    use std::os::unix::fs::OpenOptionsExt;
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let tmp = path.with_extension("tmp");
    // A leftover from an interrupted run keeps its own mode when opened:
    // start afresh, so a secret is never written into a readable file.
    match std::fs::remove_file(&tmp) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(e).with_context(|| format!("removing {}", tmp.display())),
    }
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(if secret { 0o600 } else { 0o644 })
        .open(&tmp)
        .with_context(|| format!("writing {}", tmp.display()))?;
    f.write_all(text.as_bytes())
        .and_then(|_| f.sync_all())
        .with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

fn read(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))
}

/// The deployment folder, open.
struct Folder {
    dir: PathBuf,
    plan: Deployment,
    ca: Ca,
}

impl Folder {
    fn open(dir: &Path) -> Result<Self> {
        let plan_path = dir.join("deployment.json");
        if !plan_path.is_file() {
            bail!(
                "--dir {}: no deployment.json there (start one with `homeseek deploy init --dir {} --cloud-host <name>`)",
                dir.display(),
                dir.display()
            );
        }
        let plan = Deployment::from_json(&read(&plan_path)?)
            .with_context(|| format!("{}", plan_path.display()))?;
        let ca = Ca::load(
            &read(&dir.join("ca/ca.pem"))?,
            &read(&dir.join("ca/ca-key.pem"))?,
        )
        .with_context(|| format!("the CA in {}", dir.join("ca").display()))?;
        let dir = dir
            .canonicalize()
            .with_context(|| format!("--dir {}", dir.display()))?;
        Ok(Self { dir, plan, ca })
    }

    fn bundle(&self, rel: &str) -> PathBuf {
        self.dir.join(rel)
    }

    /// Writes a certificate and key into a bundle, with the certificate of
    /// the CA its peers are checked against.
    fn put_cert(&self, rel: &str, trust: &str, issued: &homeseek_deploy::Issued) -> Result<()> {
        let b = self.bundle(rel);
        write(&b.join("ca.pem"), trust, false)?;
        write(&b.join("cert.pem"), &issued.cert_pem, false)?;
        write(&b.join("key.pem"), &issued.key_pem, true)
    }

    /// A home's own CA: it signs the home router's server certificate and
    /// the home's devices' certificates, and the home's devices trust it
    /// alone, so no other home's certificate passes for this home's router.
    fn home_ca(&self, home: &str) -> Result<Ca> {
        let d = self.bundle(&format!("homes/{home}/ca"));
        Ca::load(&read(&d.join("ca.pem"))?, &read(&d.join("ca-key.pem"))?)
            .with_context(|| format!("home {home}'s CA in {}", d.display()))
    }

    /// Writes every configuration from the plan (certificates are issued
    /// once, by the commands that add their holders).
    fn render(&self) -> Result<()> {
        self.plan.validate()?;
        // The plan holds the family members' search tokens.
        write(
            &self.dir.join("deployment.json"),
            &self.plan.to_json(),
            true,
        )?;
        for f in render::bundle_files(&self.plan, &self.dir.display().to_string()) {
            write(&self.bundle(&f.path), &f.text, f.secret)?;
        }
        Ok(())
    }
}

fn copy_line(from: &Path, to: &str) -> String {
    format!("  {}/  ->  {to}", from.display())
}

fn restart_cloud(f: &Folder) -> String {
    format!(
        "On the cloud host: install {} as the cloud router's configuration and restart it \
(systemctl restart homeseek-router); the other homes' gateways reconnect by themselves.",
        f.bundle("cloud/router/router.json5").display()
    )
}

fn restart_home(f: &Folder, home: &str) -> String {
    format!(
        "On home {home}'s gateway: install {} as its router's configuration and restart the router \
(systemctl restart homeseek-router); the home's devices reconnect by themselves.",
        f.bundle(&format!("homes/{home}/router/router.json5")).display()
    )
}

pub fn run(cmd: &DeployCmd) -> Result<()> {
    match cmd {
        DeployCmd::Init(a) => init(a),
        DeployCmd::AddHome(a) => add_home(a),
        DeployCmd::AddDevice(a) => add_device(a),
        DeployCmd::AddMember(a) => add_member(a),
        DeployCmd::Revoke(a) => revoke(a),
        DeployCmd::Request(a) => request(a),
        DeployCmd::Render(a) => render_only(&a.dir),
    }
}

/// `homeseek deploy render`: the plan's configurations again; needs no CA
/// (nothing is issued).
fn render_only(dir: &Path) -> Result<()> {
    let plan_path = dir.join("deployment.json");
    let plan = Deployment::from_json(&read(&plan_path)?)
        .with_context(|| format!("{}", plan_path.display()))?;
    let dir = dir
        .canonicalize()
        .with_context(|| format!("--dir {}", dir.display()))?;
    for f in render::bundle_files(&plan, &dir.display().to_string()) {
        write(&dir.join(&f.path), &f.text, f.secret)?;
    }
    println!(
        "wrote every configuration in {} again from its plan",
        dir.display()
    );
    println!("Install the routers' configurations where they run and restart them (homeseek-router.service).");
    Ok(())
}

fn init(a: &InitArgs) -> Result<()> {
    let dir = &a.dir.dir;
    if dir.join("deployment.json").exists() {
        bail!("--dir {}: a deployment is already there", dir.display());
    }
    let plan = Deployment::new(
        Cloud {
            host: a.cloud_host.clone(),
            tls_port: a.tls_port,
            services_port: a.services_port,
        },
        if a.in_place {
            TlsPaths::InPlace
        } else {
            TlsPaths::Installed
        },
    )?;
    let ca = Ca::generate("homeseek private CA", now_s())?;
    write(&dir.join("ca/ca.pem"), ca.cert_pem(), false)?;
    write(&dir.join("ca/ca-key.pem"), &ca.key_pem(), true)?;
    write(&dir.join("deployment.json"), &plan.to_json(), true)?;
    let f = Folder::open(dir)?;
    let cloud = f.ca.issue(
        CLOUD_CN,
        std::slice::from_ref(&f.plan.cloud.host),
        Usage::Server,
        now_s(),
    )?;
    f.put_cert("cloud/router", f.ca.cert_pem(), &cloud)?;
    f.render()?;
    println!("deployment started in {}", f.dir.display());
    println!(
        "Keep {} on this machine only.",
        f.dir.join("ca/ca-key.pem").display()
    );
    println!("Copy to the cloud host ({}):", f.plan.cloud.host);
    println!(
        "{}",
        copy_line(
            &f.bundle("cloud/router"),
            "/etc/homeseek/tls/router/ (router.json5 to /etc/homeseek/router.json5)"
        )
    );
    println!("Next: homeseek deploy add-home --dir {}", f.dir.display());
    Ok(())
}

fn add_home(a: &AddHomeArgs) -> Result<()> {
    let mut f = Folder::open(&a.dir.dir)?;
    let id = match &a.id {
        Some(id) => id.clone(),
        None => format!("h-{}", random_hex(4)?),
    };
    if f.plan.home(&id).is_some() {
        bail!("--id {id}: already a home of this deployment");
    }
    f.plan.homes.push(Home {
        id: id.clone(),
        gateway_host: a.gateway_host.clone(),
        lan_bind: a.lan_bind.clone(),
        lan_port: a.lan_port,
        devices: vec![Device {
            name: "gateway".into(),
            role: Role::Gateway,
            agents: vec![],
        }],
        family: vec![],
    });
    f.plan.validate()?;
    let rel = format!("homes/{id}/router");
    let sans = vec![a.gateway_host.clone()];
    // The home's own CA, kept here beside the deployment's.
    let home_ca = Ca::generate(&format!("homeseek home {id} CA"), now_s())?;
    write(
        &f.bundle(&format!("homes/{id}/ca/ca.pem")),
        home_ca.cert_pem(),
        false,
    )?;
    write(
        &f.bundle(&format!("homes/{id}/ca/ca-key.pem")),
        &home_ca.key_pem(),
        true,
    )?;
    // The home router: a server certificate from the home's CA for its
    // devices (subjectAltName its LAN name), and a client certificate from
    // the deployment's CA for the cloud link (CN the home id), one key.
    // It trusts both CAs: its devices' and the cloud's.
    let b = f.bundle(&rel);
    let trust = format!("{}{}", home_ca.cert_pem(), f.ca.cert_pem());
    match &a.csr {
        Some(csr) => {
            let text = read(csr)?;
            let to_cloud =
                f.ca.sign_request(&text, &id, &[], Usage::Client, now_s())
                    .with_context(|| format!("--csr {}", csr.display()))?;
            let to_home = home_ca
                .sign_request(&text, &id, &sans, Usage::Server, now_s())
                .with_context(|| format!("--csr {}", csr.display()))?;
            write(&b.join("ca.pem"), &trust, false)?;
            write(&b.join("cert.pem"), &to_cloud, false)?;
            write(&b.join("listen-cert.pem"), &to_home, false)?;
        }
        None => {
            let (csr, key) = pki::request(&id)?;
            let to_cloud = f.ca.sign_request(&csr, &id, &[], Usage::Client, now_s())?;
            let to_home = home_ca.sign_request(&csr, &id, &sans, Usage::Server, now_s())?;
            write(&b.join("ca.pem"), &trust, false)?;
            write(&b.join("cert.pem"), &to_cloud, false)?;
            write(&b.join("listen-cert.pem"), &to_home, false)?;
            write(&b.join("key.pem"), &key, true)?;
        }
    }
    let gw = f.plan.home(&id).expect("just added").gateway().clone();
    let issued = home_ca.issue(&device_cn(&id, &gw), &[], Usage::Client, now_s())?;
    f.put_cert(
        &format!("homes/{id}/devices/gateway"),
        home_ca.cert_pem(),
        &issued,
    )?;
    f.render()?;
    println!("home {id} added");
    println!("Copy to its gateway:");
    println!(
        "{}",
        copy_line(
            &f.bundle(&rel),
            "/etc/homeseek/tls/router/ (router.json5 to /etc/homeseek/router.json5)"
        )
    );
    if a.csr.is_some() {
        println!("  (key.pem is the one `homeseek deploy request` made there)");
    }
    println!(
        "{}",
        copy_line(&f.bundle(&format!("homes/{id}/devices/gateway")), &format!("/etc/homeseek/tls/gateway/ (run: homeseek --home {id} --config client.json5 gateway --family family.json)"))
    );
    println!("{}", restart_cloud(&f));
    println!("Add its devices: homeseek deploy add-device --dir {} --home {id} --role edge --name <node>", f.dir.display());
    Ok(())
}

fn add_device(a: &AddDeviceArgs) -> Result<()> {
    let mut f = Folder::open(&a.dir.dir)?;
    let role = match Role::parse(&a.role) {
        Some(Role::Gateway) => bail!("--role gateway: a home has one gateway, made by add-home"),
        Some(r) => r,
        None => bail!("--role {}: give edge, agent or household", a.role),
    };
    let agents = match role {
        Role::Agent if a.agents.is_empty() => vec![a.name.clone()],
        Role::Agent => a.agents.clone(),
        _ if !a.agents.is_empty() => bail!("--agents: only an agent device runs agents"),
        _ => vec![],
    };
    let device = Device {
        name: a.name.clone(),
        role,
        agents,
    };
    let home = f
        .plan
        .home_mut(&a.home)
        .with_context(|| format!("--home {}: not a home of this deployment", a.home))?;
    home.devices.push(device.clone());
    f.plan.validate()?;
    let rel = format!("homes/{}/devices/{}", a.home, a.name);
    let home_ca = f.home_ca(&a.home)?;
    let issued = home_ca.issue(&device_cn(&a.home, &device), &[], Usage::Client, now_s())?;
    f.put_cert(&rel, home_ca.cert_pem(), &issued)?;
    f.render()?;
    println!(
        "device {} ({}) added to home {}",
        a.name,
        role.as_str(),
        a.home
    );
    println!("Copy to the device:");
    println!(
        "{}",
        copy_line(
            &f.bundle(&rel),
            &format!(
                "/etc/homeseek/tls/{}/ (run: homeseek --home {} --config client.json5 …)",
                a.name, a.home
            )
        )
    );
    println!("{}", restart_home(&f, &a.home));
    Ok(())
}

fn add_member(a: &AddMemberArgs) -> Result<()> {
    let mut f = Folder::open(&a.dir.dir)?;
    let token = random_hex(32)?;
    let home = f
        .plan
        .home_mut(&a.home)
        .with_context(|| format!("--home {}: not a home of this deployment", a.home))?;
    home.family.push(Member {
        name: a.name.clone(),
        token,
    });
    f.plan.validate()?;
    let rel = format!("homes/{}/family/{}", a.home, a.name);
    let issued =
        f.ca.issue(&member_cn(&a.home, &a.name), &[], Usage::Client, now_s())?;
    f.put_cert(&rel, f.ca.cert_pem(), &issued)?;
    f.render()?;
    println!("family member {} enrolled in home {}", a.name, a.home);
    println!("Give the member (privately):");
    println!(
        "{}",
        copy_line(
            &f.bundle(&rel),
            "their device (client.json5, the certificate, and the search token `token`)"
        )
    );
    println!(
        "{}",
        copy_line(
            &f.bundle(&format!("homes/{}/devices/gateway", a.home)),
            "the home's gateway: family.json (read at every request; no restart)"
        )
    );
    println!("{}", restart_cloud(&f));
    Ok(())
}

fn revoke(a: &RevokeArgs) -> Result<()> {
    let mut f = Folder::open(&a.dir.dir)?;
    let Some(home) = f.plan.home(&a.home).cloned() else {
        bail!("--home {}: not a home of this deployment", a.home);
    };
    let mut cns = Vec::new();
    let mut gone = Vec::new();
    let restart;
    if let Some(name) = &a.device {
        let Some(d) = home.devices.iter().find(|d| &d.name == name) else {
            bail!("--device {name}: not a device of home {}", a.home);
        };
        if d.role == Role::Gateway {
            bail!("--device {name}: the gateway goes with the home (--whole-home)");
        }
        cns.push(device_cn(&a.home, d));
        gone.push(format!("homes/{}/devices/{name}", a.home));
        f.plan
            .home_mut(&a.home)
            .expect("exists")
            .devices
            .retain(|d| &d.name != name);
        restart = restart_home(&f, &a.home);
    } else if let Some(name) = &a.member {
        if !home.family.iter().any(|m| &m.name == name) {
            bail!("--member {name}: not a family member of home {}", a.home);
        }
        cns.push(member_cn(&a.home, name));
        gone.push(format!("homes/{}/family/{name}", a.home));
        f.plan
            .home_mut(&a.home)
            .expect("exists")
            .family
            .retain(|m| &m.name != name);
        restart = format!(
            "{}\nOn home {}'s gateway: install {} (the member's search token is gone from it; it is read at every request).",
            restart_cloud(&f),
            a.home,
            f.bundle(&format!("homes/{}/devices/gateway/family.json", a.home)).display()
        );
    } else if a.whole_home {
        cns.push(home.id.clone());
        cns.extend(home.devices.iter().map(|d| device_cn(&a.home, d)));
        cns.extend(home.family.iter().map(|m| member_cn(&a.home, &m.name)));
        gone.push(format!("homes/{}", a.home));
        f.plan.homes.retain(|h| h.id != a.home);
        restart = restart_cloud(&f);
    } else {
        bail!("say what to revoke: --device NAME, --member NAME or --whole-home");
    }
    let stamp_s = now_s();
    f.plan.revoked.extend(cns.iter().map(|cn| Revoked {
        cn: cn.clone(),
        stamp_s,
    }));
    f.render()?;
    for g in &gone {
        let p = f.bundle(g);
        if p.exists() {
            std::fs::remove_dir_all(&p).with_context(|| format!("removing {}", p.display()))?;
        }
    }
    println!("revoked: {}", cns.join(", "));
    println!("{restart}");
    println!(
        "Until then the certificate still works. zenoh has no revocation lists: a revoked CN is one no rule names, so its link, if it comes up, carries nothing."
    );
    Ok(())
}

fn request(a: &RequestArgs) -> Result<()> {
    homeseek_deploy::model::check_name("--cn", &a.cn)?;
    let (csr, key) = pki::request(&a.cn)?;
    write(&a.out.join("key.pem"), &key, true)?;
    write(&a.out.join("request.pem"), &csr, false)?;
    println!(
        "wrote {} (keep it here) and {} (give it to the installer: homeseek deploy add-home --id {} --csr request.pem)",
        a.out.join("key.pem").display(),
        a.out.join("request.pem").display(),
        a.cn
    );
    Ok(())
}
