//! Endpoint flags (`--listen`, `--connect`) checked before zenoh sees
//! them, so that a mistake gets one sentence naming the flag and the fix.

use thiserror::Error;

/// An endpoint flag that cannot work, and the fix.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("{flag} {endpoint}: {why}")]
pub struct EndpointError {
    /// The flag (`--listen`, `--connect`).
    pub flag: String,
    /// The endpoint as given.
    pub endpoint: String,
    /// What is wrong, and what to give instead.
    pub why: String,
}

/// The transports this build speaks.
pub const PROTOCOLS: [&str; 3] = ["tcp", "tls", "unixsock-stream"];

/// Checks an endpoint flag before zenoh sees it, so that a mistake gets one
/// sentence naming the flag and the fix. A `--listen` TCP port is also
/// tried, so that one already in use is said so.
pub fn check_endpoint(flag: &str, text: &str) -> Result<(), EndpointError> {
    let listen = flag == "--listen";
    let no = |why: &str| EndpointError {
        flag: flag.to_owned(),
        endpoint: text.to_owned(),
        why: why.to_owned(),
    };
    let Some((proto, rest)) = text.split_once('/') else {
        return Err(no(&format!(
            "an endpoint names its protocol first, e.g. {flag} tcp/{text}"
        )));
    };
    if !PROTOCOLS.contains(&proto) {
        return Err(no(&format!(
            "this build speaks {} only",
            PROTOCOLS.join(", ")
        )));
    }
    // zenoh's endpoint metadata (`#…`) and configuration (`?…`) may follow.
    let address = rest.split(['#', '?']).next().unwrap_or_default();
    if proto == "unixsock-stream" {
        if address.is_empty() {
            return Err(no(
                "give the socket's path, e.g. unixsock-stream//run/homeseek.sock",
            ));
        }
        return Ok(());
    }
    let Some((host, port)) = address.rsplit_once(':') else {
        return Err(no("give host and port, e.g. tcp/127.0.0.1:7447"));
    };
    let port: u16 = port
        .parse()
        .map_err(|_| no(&format!("`{port}` is not a port (0 to 65535)")))?;
    if host.is_empty() {
        return Err(no(&format!("give the host, e.g. tcp/127.0.0.1:{port}")));
    }
    if !listen && port == 0 {
        return Err(no(
            "port 0 only means 'any port' for --listen; give the port to connect to",
        ));
    }
    let ip = host.trim_start_matches('[').trim_end_matches(']');
    if let (true, Ok(ip)) = (listen, ip.parse::<std::net::IpAddr>()) {
        if port != 0 {
            match std::net::TcpListener::bind((ip, port)) {
                Ok(_) => {}
                Err(e) if e.kind() == std::io::ErrorKind::AddrInUse => return Err(no(&format!(
                    "port {port} is already in use (another gateway or router?); stop it or give another port"
                ))),
                Err(e) if e.kind() == std::io::ErrorKind::AddrNotAvailable => return Err(no(&format!(
                    "this machine has no address {ip}; give one of its own, or 127.0.0.1"
                ))),
                Err(e) if e.kind() == std::io::ErrorKind::PermissionDenied => return Err(no(&format!(
                    "port {port} needs privileges; give a port above 1023"
                ))),
                Err(e) => return Err(no(&format!("cannot listen there: {e}"))),
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn why(flag: &str, text: &str) -> String {
        check_endpoint(flag, text).unwrap_err().to_string()
    }

    #[test]
    fn good_endpoints_pass() {
        check_endpoint("--connect", "tcp/127.0.0.1:7447").unwrap();
        check_endpoint("--connect", "tcp/[::1]:7447#iface=lo").unwrap();
        check_endpoint("--listen", "tcp/127.0.0.1:0").unwrap();
        check_endpoint("--listen", "unixsock-stream//tmp/homeseek.sock").unwrap();
        check_endpoint("--connect", "tls/localhost:7448").unwrap();
    }

    #[test]
    fn each_mistake_names_the_flag_and_the_fix() {
        assert_eq!(
            why("--connect", "127.0.0.1:7447"),
            "--connect 127.0.0.1:7447: an endpoint names its protocol first, e.g. --connect tcp/127.0.0.1:7447"
        );
        assert!(
            why("--connect", "quic/host:7447").contains("speaks tcp, tls, unixsock-stream only")
        );
        assert!(why("--connect", "tcp/host").contains("give host and port"));
        assert!(why("--connect", "tcp/host:70000").contains("`70000` is not a port"));
        assert!(why("--connect", "tcp/:7447").contains("give the host"));
        assert!(why("--connect", "tcp/127.0.0.1:0").contains("port 0 only means 'any port'"));
        assert!(why("--listen", "unixsock-stream/").contains("give the socket's path"));
    }

    #[test]
    fn a_listen_port_in_use_is_said_so() {
        let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let port = taken.local_addr().unwrap().port();
        let e = check_endpoint("--listen", &format!("tcp/127.0.0.1:{port}")).unwrap_err();
        assert_eq!(e.flag, "--listen");
        assert!(e.why.contains("already in use"), "{e}");
    }
}
