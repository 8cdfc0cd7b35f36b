//! TLS to a PostgreSQL server as libpq does it: `sslmode` (disable, prefer, require,
//! verify-ca, verify-full) and `sslrootcert`, from the URL or `PGSSLMODE` / `PGSSLROOTCERT`,
//! with rustls (ring provider). As in libpq, `prefer` (the default) and `require` encrypt
//! without checking the certificate, `require` checks the chain when a root certificate file
//! exists, `verify-ca` checks the chain and `verify-full` also the host name.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rustls::client::danger::{HandshakeSignatureValid, ServerCertVerified, ServerCertVerifier};
use rustls::client::WebPkiServerVerifier;
use rustls::crypto::CryptoProvider;
use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, ServerName, UnixTime};
use rustls::{
    CertificateError, ClientConfig, DigitallySignedStruct, RootCertStore, SignatureScheme,
};

/// libpq's `sslmode`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SslMode {
    Disable,
    Prefer,
    Require,
    VerifyCa,
    VerifyFull,
}

impl SslMode {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "disable" => SslMode::Disable,
            "prefer" => SslMode::Prefer,
            "require" => SslMode::Require,
            "verify-ca" => SslMode::VerifyCa,
            "verify-full" => SslMode::VerifyFull,
            _ => return None,
        })
    }

    pub fn name(self) -> &'static str {
        match self {
            SslMode::Disable => "disable",
            SslMode::Prefer => "prefer",
            SslMode::Require => "require",
            SslMode::VerifyCa => "verify-ca",
            SslMode::VerifyFull => "verify-full",
        }
    }
}

/// A connection's TLS settings.
#[derive(Clone, Debug, PartialEq)]
pub struct Tls {
    pub mode: SslMode,
    /// The root certificates (PEM): `sslrootcert`, or libpq's `~/.postgresql/root.crt`.
    pub root_cert: Option<PathBuf>,
}

/// Takes `sslmode` and `sslrootcert` out of a URL's query (the PostgreSQL client crate knows
/// neither verify mode) and settles them with the environment, as libpq does: the URL first,
/// then `PGSSLMODE` and `PGSSLROOTCERT`, then `prefer` and `~/.postgresql/root.crt`.
pub fn split(url: &str) -> Result<(String, Tls), String> {
    let (base, query) = url.split_once('?').unwrap_or((url, ""));
    let (mut mode, mut root) = (None, None);
    let mut rest = Vec::new();
    for kv in query.split('&').filter(|s| !s.is_empty()) {
        match kv.split_once('=') {
            Some(("sslmode", v)) => mode = Some(v.to_string()),
            Some(("sslrootcert", v)) => root = Some(v.to_string()),
            _ => rest.push(kv),
        }
    }
    let mode = mode.or_else(|| std::env::var("PGSSLMODE").ok());
    let mode = match mode.as_deref() {
        None | Some("") => SslMode::Prefer,
        Some(m) => SslMode::parse(m).ok_or_else(|| {
            format!("sslmode={m}: one of disable, prefer, require, verify-ca, verify-full")
        })?,
    };
    let root = root
        .or_else(|| std::env::var("PGSSLROOTCERT").ok())
        .filter(|r| !r.is_empty())
        .map(PathBuf::from)
        .or_else(|| {
            let home = std::env::var_os("HOME")?;
            let p = PathBuf::from(home).join(".postgresql/root.crt");
            p.exists().then_some(p)
        });
    let url = match rest.is_empty() {
        true => base.to_string(),
        false => format!("{base}?{}", rest.join("&")),
    };
    Ok((
        url,
        Tls {
            mode,
            root_cert: root,
        },
    ))
}

impl Tls {
    /// The mode's check: none for prefer and require without a root file; the chain for
    /// verify-ca and require with one; the chain and the host for verify-full.
    fn checks(&self) -> (bool, bool) {
        match self.mode {
            SslMode::Disable | SslMode::Prefer => (false, false),
            SslMode::Require => (self.root_cert.is_some(), false),
            SslMode::VerifyCa => (true, false),
            SslMode::VerifyFull => (true, true),
        }
    }

    /// The rustls client config for this connection; an error names what is missing.
    pub fn client_config(&self) -> Result<ClientConfig, String> {
        // rustls 0.23.48 deprecates the ring provider for its lack of post-quantum key
        // exchange; ring builds with a plain C compiler, where aws-lc-rs needs a heavier
        // toolchain, and the classical key exchange is what libpq offers too.
        #[allow(deprecated)]
        let provider = Arc::new(rustls::crypto::ring::default_provider());
        let builder = ClientConfig::builder_with_provider(provider.clone())
            .with_safe_default_protocol_versions()
            .map_err(|e| e.to_string())?;
        let verifier: Arc<dyn ServerCertVerifier> = match self.checks() {
            (false, _) => Arc::new(Unchecked(provider)),
            (true, host) => {
                let path = self.root_cert.as_deref().ok_or_else(|| {
                    format!(
                        "sslmode={} needs the CA's certificate: give sslrootcert=FILE (or \
                         PGSSLROOTCERT, or ~/.postgresql/root.crt)",
                        self.mode.name()
                    )
                })?;
                let roots = Arc::new(read_roots(path)?);
                let chain = WebPkiServerVerifier::builder_with_provider(roots, provider)
                    .build()
                    .map_err(|e| format!("sslrootcert={}: {e}", path.display()))?;
                match host {
                    true => chain,
                    false => Arc::new(ChainOnly(chain)),
                }
            }
        };
        Ok(builder
            .dangerous()
            .with_custom_certificate_verifier(verifier)
            .with_no_client_auth())
    }

    /// A connection failure in words that name the check that refused it.
    pub fn explain(&self, message: &str, host: &str) -> String {
        let root = self
            .root_cert
            .as_deref()
            .map_or("(none)".into(), |p| p.display().to_string());
        if message.contains("UnknownIssuer") || message.contains("BadSignature") {
            format!(
                "the server's certificate is not signed by the CA of sslrootcert={root} \
                 (sslmode={})",
                self.mode.name()
            )
        } else if message.contains("NotValidForName") || message.contains("not valid for name") {
            format!(
                "the server's certificate is not made out to host `{host}` (sslmode=verify-full)"
            )
        } else if message.contains("no encryption") {
            format!(
                "{message}; the server takes TLS connections only: use sslmode=require or \
                 stronger (sslmode={} here)",
                self.mode.name()
            )
        } else if message.contains("server does not support TLS") {
            format!(
                "{message}: the server has TLS off, and sslmode={} requires it",
                self.mode.name()
            )
        } else {
            message.to_string()
        }
    }
}

fn read_roots(path: &Path) -> Result<RootCertStore, String> {
    let bad = |e: String| format!("sslrootcert={}: {e}", path.display());
    let certs: Vec<CertificateDer> = CertificateDer::pem_file_iter(path)
        .map_err(|e| bad(e.to_string()))?
        .collect::<Result<_, _>>()
        .map_err(|e| bad(e.to_string()))?;
    if certs.is_empty() {
        return Err(bad("no PEM certificate in it".into()));
    }
    let mut roots = RootCertStore::empty();
    for c in certs {
        roots.add(c).map_err(|e| bad(e.to_string()))?;
    }
    Ok(roots)
}

/// libpq's prefer and require: encrypted, the certificate unchecked (its signatures over the
/// handshake still are).
#[derive(Debug)]
struct Unchecked(Arc<CryptoProvider>);

impl ServerCertVerifier for Unchecked {
    fn verify_server_cert(
        &self,
        _: &CertificateDer<'_>,
        _: &[CertificateDer<'_>],
        _: &ServerName<'_>,
        _: &[u8],
        _: UnixTime,
    ) -> Result<ServerCertVerified, rustls::Error> {
        Ok(ServerCertVerified::assertion())
    }

    fn verify_tls12_signature(
        &self,
        message: &[u8],
        cert: &CertificateDer<'_>,
        dss: &DigitallySignedStruct,
    ) -> Result<HandshakeSignatureValid, rustls::Error> {
        let algs = &self.0.signature_verification_algorithms;
        rustls::crypto::verify_tls12_signature(message, cert, dss, algs)
    }

    fn verify_tls13_signature(
        &self,
        message: &[u8],
        cert: &CertificateDer<'_>,
        dss: &DigitallySignedStruct,
    ) -> Result<HandshakeSignatureValid, rustls::Error> {
        let algs = &self.0.signature_verification_algorithms;
        rustls::crypto::verify_tls13_signature(message, cert, dss, algs)
    }

    fn supported_verify_schemes(&self) -> Vec<SignatureScheme> {
        self.0.signature_verification_algorithms.supported_schemes()
    }
}

/// libpq's verify-ca: the chain to the root checked, the host name not.
#[derive(Debug)]
struct ChainOnly(Arc<WebPkiServerVerifier>);

impl ServerCertVerifier for ChainOnly {
    fn verify_server_cert(
        &self,
        end: &CertificateDer<'_>,
        middle: &[CertificateDer<'_>],
        name: &ServerName<'_>,
        ocsp: &[u8],
        now: UnixTime,
    ) -> Result<ServerCertVerified, rustls::Error> {
        match self.0.verify_server_cert(end, middle, name, ocsp, now) {
            Err(rustls::Error::InvalidCertificate(
                CertificateError::NotValidForName | CertificateError::NotValidForNameContext { .. },
            )) => Ok(ServerCertVerified::assertion()),
            other => other,
        }
    }

    fn verify_tls12_signature(
        &self,
        message: &[u8],
        cert: &CertificateDer<'_>,
        dss: &DigitallySignedStruct,
    ) -> Result<HandshakeSignatureValid, rustls::Error> {
        self.0.verify_tls12_signature(message, cert, dss)
    }

    fn verify_tls13_signature(
        &self,
        message: &[u8],
        cert: &CertificateDer<'_>,
        dss: &DigitallySignedStruct,
    ) -> Result<HandshakeSignatureValid, rustls::Error> {
        self.0.verify_tls13_signature(message, cert, dss)
    }

    fn supported_verify_schemes(&self) -> Vec<SignatureScheme> {
        self.0.supported_verify_schemes()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ssl_settings_leave_the_url_and_unknown_modes_are_refused() {
        let (url, tls) = split(
            "postgresql://u@h:5/db?sslmode=verify-full&sslrootcert=/ca.pem&application_name=x",
        )
        .unwrap();
        assert_eq!(url, "postgresql://u@h:5/db?application_name=x");
        assert_eq!(tls.mode, SslMode::VerifyFull);
        assert_eq!(tls.root_cert, Some(PathBuf::from("/ca.pem")));
        let (url, tls) = split("postgresql://u@h/db?sslmode=disable").unwrap();
        assert_eq!(
            (url.as_str(), tls.mode),
            ("postgresql://u@h/db", SslMode::Disable)
        );
        assert!(split("postgresql://u@h/db?sslmode=allow-ish").is_err());
    }

    #[test]
    fn a_verify_mode_without_a_root_certificate_is_refused() {
        let tls = Tls {
            mode: SslMode::VerifyCa,
            root_cert: None,
        };
        let e = tls.client_config().unwrap_err();
        assert!(e.contains("sslrootcert"), "{e}");
        let tls = Tls {
            mode: SslMode::Require,
            root_cert: None,
        };
        assert!(tls.client_config().is_ok());
    }
}
