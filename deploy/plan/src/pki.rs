//! The deployment's private CA and the certificates it signs (P-256 ECDSA).
//!
//! The deployment's CA signs what the cloud router sees: its own server
//! certificate (CN [`crate::CLOUD_CN`], SAN the cloud's DNS name), each home
//! router's client certificate for the cloud link (CN the home id), each
//! family member's client certificate. Each home has a CA of its own for
//! its LAN: its router's server certificate (SAN the gateway's LAN name) and
//! its devices' client certificates; the devices trust that CA alone, so no
//! other home's certificate passes for their router. zenoh's TLS checks a
//! peer's chain against the CA its configuration names, its host name
//! against the SAN, and its access control matches the CN exactly.
//!
//! Clocks are injected: validity starts at the `now_s` given.

use rcgen::{
    BasicConstraints, CertificateParams, CertificateSigningRequestParams, DnType,
    ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair, KeyUsagePurpose, SanType,
};
use thiserror::Error;

/// A certificate could not be made or read.
#[derive(Debug, Error)]
pub enum PkiError {
    #[error("{what}: {source}")]
    Rcgen {
        what: String,
        #[source]
        source: rcgen::Error,
    },
    #[error("certificate request: its CN is `{found}`, this one must be `{want}`")]
    WrongCn { found: String, want: String },
    #[error("certificate request: it has no CN (this one must be `{want}`)")]
    NoCn { want: String },
    #[error("validity: {0}")]
    Time(String),
}

fn rc(what: &str) -> impl FnOnce(rcgen::Error) -> PkiError + '_ {
    move |source| PkiError::Rcgen {
        what: what.to_owned(),
        source,
    }
}

/// How long a CA and a leaf certificate are valid, days.
pub const CA_DAYS: u64 = 3650;
/// Leaf certificates (routers, devices, family members), days.
pub const LEAF_DAYS: u64 = 825;

/// A certificate and its private key, PEM.
#[derive(Debug, Clone)]
pub struct Issued {
    pub cert_pem: String,
    pub key_pem: String,
}

/// What a leaf certificate is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Usage {
    /// A TLS server (the cloud router).
    Server,
    /// A TLS client (devices, family members).
    Client,
    /// Both: a home router serves its devices and dials the cloud.
    Both,
}

fn validity(params: &mut CertificateParams, now_s: u64, days: u64) -> Result<(), PkiError> {
    let at = |s: u64| {
        time::OffsetDateTime::from_unix_timestamp(s as i64)
            .map_err(|e| PkiError::Time(e.to_string()))
    };
    // An hour back, for clocks a little behind.
    params.not_before = at(now_s.saturating_sub(3600))?;
    params.not_after = at(now_s + days * 86_400)?;
    Ok(())
}

/// The deployment's CA: its certificate and key, loaded or new.
pub struct Ca {
    cert_pem: String,
    key: KeyPair,
}

impl Ca {
    /// A new CA named `name`, valid [`CA_DAYS`] from `now_s`.
    pub fn generate(name: &str, now_s: u64) -> Result<Self, PkiError> {
        let key = KeyPair::generate().map_err(rc("CA key"))?;
        let mut params = CertificateParams::default();
        params.distinguished_name = rcgen::DistinguishedName::new();
        params.distinguished_name.push(DnType::CommonName, name);
        params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
        params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
        validity(&mut params, now_s, CA_DAYS)?;
        let cert = params.self_signed(&key).map_err(rc("CA certificate"))?;
        Ok(Self {
            cert_pem: cert.pem(),
            key,
        })
    }

    /// A CA from its files' contents.
    pub fn load(cert_pem: &str, key_pem: &str) -> Result<Self, PkiError> {
        let key = KeyPair::from_pem(key_pem).map_err(rc("CA key"))?;
        // Parsed once here, so a bad certificate is said now, not at signing.
        Issuer::from_ca_cert_pem(cert_pem, &key).map_err(rc("CA certificate"))?;
        Ok(Self {
            cert_pem: cert_pem.to_owned(),
            key,
        })
    }

    /// The CA's certificate, PEM (every router and device trusts it).
    pub fn cert_pem(&self) -> &str {
        &self.cert_pem
    }

    /// The CA's private key, PEM (kept on the admin machine only).
    pub fn key_pem(&self) -> String {
        self.key.serialize_pem()
    }

    fn leaf_params(
        cn: &str,
        dns: &[String],
        usage: Usage,
        now_s: u64,
    ) -> Result<CertificateParams, PkiError> {
        let mut params = CertificateParams::default();
        params.distinguished_name = rcgen::DistinguishedName::new();
        params.distinguished_name.push(DnType::CommonName, cn);
        params.subject_alt_names = dns
            .iter()
            .map(|d| match d.parse::<std::net::IpAddr>() {
                Ok(ip) => Ok(SanType::IpAddress(ip)),
                Err(_) => {
                    d.as_str()
                        .try_into()
                        .map(SanType::DnsName)
                        .map_err(|e| PkiError::Rcgen {
                            what: format!("subjectAltName `{d}`"),
                            source: e,
                        })
                }
            })
            .collect::<Result<_, _>>()?;
        params.is_ca = IsCa::ExplicitNoCa;
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        params.extended_key_usages = match usage {
            Usage::Server => vec![ExtendedKeyUsagePurpose::ServerAuth],
            Usage::Client => vec![ExtendedKeyUsagePurpose::ClientAuth],
            Usage::Both => vec![
                ExtendedKeyUsagePurpose::ServerAuth,
                ExtendedKeyUsagePurpose::ClientAuth,
            ],
        };
        params.use_authority_key_identifier_extension = true;
        validity(&mut params, now_s, LEAF_DAYS)?;
        Ok(params)
    }

    /// A new key and a certificate for it: CN `cn`, subjectAltNames `dns`
    /// (DNS names or IP addresses).
    pub fn issue(
        &self,
        cn: &str,
        dns: &[String],
        usage: Usage,
        now_s: u64,
    ) -> Result<Issued, PkiError> {
        let key = KeyPair::generate().map_err(rc("key"))?;
        let params = Self::leaf_params(cn, dns, usage, now_s)?;
        let issuer =
            Issuer::from_ca_cert_pem(&self.cert_pem, &self.key).map_err(rc("CA certificate"))?;
        let cert = params.signed_by(&key, &issuer).map_err(rc("certificate"))?;
        Ok(Issued {
            cert_pem: cert.pem(),
            key_pem: key.serialize_pem(),
        })
    }

    /// Signs a certificate request made on another machine (its key never
    /// leaves it). Only the request's public key is used, and its CN must be
    /// `cn`: the CA decides the name, the usage and the validity.
    pub fn sign_request(
        &self,
        csr_pem: &str,
        cn: &str,
        dns: &[String],
        usage: Usage,
        now_s: u64,
    ) -> Result<String, PkiError> {
        let csr = CertificateSigningRequestParams::from_pem(csr_pem)
            .map_err(rc("certificate request"))?;
        let found = csr
            .params
            .distinguished_name
            .get(&DnType::CommonName)
            .map(|v| match v {
                rcgen::DnValue::Utf8String(s) => s.clone(),
                rcgen::DnValue::PrintableString(s) => s.as_str().to_owned(),
                rcgen::DnValue::Ia5String(s) => s.as_str().to_owned(),
                other => format!("{other:?}"),
            });
        match found {
            None => return Err(PkiError::NoCn { want: cn.into() }),
            Some(f) if f != cn => {
                return Err(PkiError::WrongCn {
                    found: f,
                    want: cn.into(),
                })
            }
            Some(_) => {}
        }
        let signed = CertificateSigningRequestParams {
            params: Self::leaf_params(cn, dns, usage, now_s)?,
            public_key: csr.public_key,
        };
        let issuer =
            Issuer::from_ca_cert_pem(&self.cert_pem, &self.key).map_err(rc("CA certificate"))?;
        Ok(signed.signed_by(&issuer).map_err(rc("certificate"))?.pem())
    }
}

/// A new key and a certificate request for CN `cn`, made where the key will
/// live (the home gateway); the CA signs it with [`Ca::sign_request`].
pub fn request(cn: &str) -> Result<(String, String), PkiError> {
    let key = KeyPair::generate().map_err(rc("key"))?;
    let mut params = CertificateParams::default();
    params.distinguished_name = rcgen::DistinguishedName::new();
    params.distinguished_name.push(DnType::CommonName, cn);
    let csr = params
        .serialize_request(&key)
        .map_err(rc("certificate request"))?;
    Ok((
        csr.pem().map_err(rc("certificate request"))?,
        key.serialize_pem(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    const NOW_S: u64 = 1_797_000_000;

    #[test]
    fn a_request_is_signed_only_for_its_own_name() {
        let ca = Ca::generate("test CA", NOW_S).unwrap();
        let (csr, _key) = request("h-1a2b").unwrap();
        let cert = ca
            .sign_request(
                &csr,
                "h-1a2b",
                &["gateway.local".into()],
                Usage::Both,
                NOW_S,
            )
            .unwrap();
        assert!(cert.starts_with("-----BEGIN CERTIFICATE-----"));
        let e = ca
            .sign_request(&csr, "h-9999", &[], Usage::Both, NOW_S)
            .unwrap_err();
        assert!(e.to_string().contains("`h-1a2b`"), "{e}");
        assert!(ca
            .sign_request("not a request", "h-1a2b", &[], Usage::Both, NOW_S)
            .is_err());
    }

    #[test]
    fn a_ca_reloads_from_its_files() {
        let ca = Ca::generate("test CA", NOW_S).unwrap();
        let again = Ca::load(ca.cert_pem(), &ca.key_pem()).unwrap();
        again
            .issue("h-1a2b.edge.desk", &[], Usage::Client, NOW_S)
            .unwrap();
        assert!(Ca::load("junk", &ca.key_pem()).is_err());
    }
}
