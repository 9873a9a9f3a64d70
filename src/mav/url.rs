//! Endpoint addresses as pymavlink/MAVProxy (`udpin:HOST:PORT`) and MAVSDK
//! (`udpin://HOST:PORT`) write them.

use std::fmt;
use std::str::FromStr;

/// Which side opens the link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Kind {
    /// Bind and serve every peer that has sent to us.
    UdpIn,
    /// Send to a fixed address (where a GCS listens).
    UdpOut,
    /// Listen for TCP clients, many at once.
    TcpIn,
    /// Connect to a TCP server, reconnecting when it drops.
    TcpOut,
}

impl Kind {
    pub fn as_str(self) -> &'static str {
        match self {
            Kind::UdpIn => "udpin",
            Kind::UdpOut => "udpout",
            Kind::TcpIn => "tcpin",
            Kind::TcpOut => "tcpout",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct EndpointUrl {
    pub kind: Kind,
    pub host: String,
    pub port: u16,
    /// Injected faults (`?loss=0.3&...`, UDP only; tests and drills).
    pub faults: Option<crate::mav::faults::FaultSpec>,
    /// MAVLink 2 signing (`?signing=sign|require&key_file=PATH` or
    /// `&passphrase=TEXT`).
    pub signing: Option<SigningSpec>,
    /// `?pack=on` (UDP only): frames queued together go out packed into
    /// datagrams, as ArduPilot sends them. Off by default: a receiver that
    /// reads a datagram per message it parses (pymavlink) then drains the
    /// socket faster than it parses, so when it falls behind its backlog
    /// grows in its own buffer instead of the kernel shedding it.
    pub pack: bool,
}

#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct SigningSpec {
    pub policy: crate::mav::signing::Policy,
    pub key: KeySource,
}

/// Where the signing key comes from. A `key_file` is read by the service
/// (this layer does no I/O) before any endpoint opens.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum KeySource {
    Key(crate::mav::signing::Key),
    File(String),
}

impl KeySource {
    /// The key, once a file has been read into it.
    pub fn key(&self) -> Option<crate::mav::signing::Key> {
        match self {
            KeySource::Key(k) => Some(*k),
            KeySource::File(_) => None,
        }
    }
}

impl EndpointUrl {
    /// Reads a `key_file` (64 hex digits) with `read`, so the URL holds
    /// the key itself; errors name the file.
    pub fn resolve_key(
        &mut self,
        read: impl FnOnce(&str) -> Result<String, String>,
    ) -> Result<(), UrlError> {
        let Some(s) = &mut self.signing else {
            return Ok(());
        };
        if let KeySource::File(path) = &s.key {
            let fail = |why: String| UrlError {
                url: format!("{}:{}", self.kind.as_str(), self.port),
                why: format!("key_file {path}: {why}"),
            };
            let text = read(path).map_err(fail)?;
            let key = crate::mav::signing::Key::from_hex(&text).map_err(|e| fail(e.to_string()))?;
            s.key = KeySource::Key(key);
        }
        Ok(())
    }
}

/// Splits `pack=on|off` off a query string.
fn pack_option(q: &str) -> Result<(bool, String), String> {
    let mut pack = false;
    let mut rest = vec![];
    for kv in q.split('&').filter(|s| !s.is_empty()) {
        match kv.split_once('=') {
            Some(("pack", "on")) => pack = true,
            Some(("pack", "off")) => pack = false,
            Some(("pack", v)) => return Err(format!("pack: `{v}` is not on or off")),
            _ => rest.push(kv),
        }
    }
    Ok((pack, rest.join("&")))
}

/// Splits the signing options off a query string; the rest are faults.
fn signing_options(q: &str) -> Result<(Option<SigningSpec>, String), String> {
    use crate::mav::signing::{Key, Policy};
    let (mut policy, mut key) = (None, None);
    let mut rest = vec![];
    for kv in q.split('&').filter(|s| !s.is_empty()) {
        match kv.split_once('=') {
            Some(("signing", v)) => {
                policy = Some(match v {
                    "sign" => Policy::Sign,
                    "require" => Policy::Require,
                    _ => return Err(format!("signing: `{v}` is not sign or require")),
                })
            }
            Some(("passphrase", v)) => key = Some(KeySource::Key(Key::from_passphrase(v))),
            Some(("key_file", v)) => key = Some(KeySource::File(v.to_string())),
            _ => rest.push(kv),
        }
    }
    let spec = match (policy, key) {
        (None, None) => None,
        (Some(policy), Some(key)) => Some(SigningSpec { policy, key }),
        (Some(_), None) => return Err("signing needs key_file=PATH or passphrase=TEXT".into()),
        (None, Some(_)) => return Err("a signing key needs signing=sign or signing=require".into()),
    };
    Ok((spec, rest.join("&")))
}

impl EndpointUrl {
    /// `host:port`, with IPv6 hosts bracketed, for `ToSocketAddrs`.
    pub fn addr(&self) -> String {
        if self.host.contains(':') {
            format!("[{}]:{}", self.host, self.port)
        } else {
            format!("{}:{}", self.host, self.port)
        }
    }
}

impl fmt::Display for EndpointUrl {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.kind.as_str(), self.addr())?;
        let mut q = vec![];
        if let Some(s) = &self.signing {
            // The key stays out of logs.
            q.push(format!(
                "signing={}",
                match s.policy {
                    crate::mav::signing::Policy::Sign => "sign",
                    crate::mav::signing::Policy::Require => "require",
                }
            ));
        }
        if self.pack {
            q.push("pack=on".to_string());
        }
        if let Some(fs) = &self.faults {
            q.push(fs.query());
        }
        if !q.is_empty() {
            write!(f, "?{}", q.join("&"))?;
        }
        Ok(())
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("bad endpoint `{url}`: {why} (expected udpin:HOST:PORT, udpout:HOST:PORT, tcpin:HOST:PORT, tcpout:HOST:PORT, or the same with `://`)")]
pub struct UrlError {
    pub url: String,
    pub why: String,
}

impl FromStr for EndpointUrl {
    type Err = UrlError;

    fn from_str(s: &str) -> Result<Self, UrlError> {
        let err = |why: &str| UrlError {
            url: s.to_string(),
            why: why.to_string(),
        };
        let (s_url, query) = match s.split_once('?') {
            Some((u, q)) => (u, Some(q)),
            None => (s, None),
        };
        let (scheme, rest) = if let Some((a, b)) = s_url.split_once("://") {
            (a, b)
        } else if let Some((a, b)) = s_url.split_once(':') {
            (a, b)
        } else {
            return Err(err("no scheme"));
        };
        // pymavlink: `udp:` listens (= udpin), `tcp:` connects (= tcpout).
        // MAVSDK: `udp://` listens, `tcp://` connects, `udpin://`,
        // `udpout://`, `tcpin://`, `tcpout://` as named.
        let kind = match scheme.to_ascii_lowercase().as_str() {
            "udpin" | "udp" => Kind::UdpIn,
            "udpout" => Kind::UdpOut,
            "tcpin" => Kind::TcpIn,
            "tcpout" | "tcp" => Kind::TcpOut,
            other => return Err(err(&format!("unknown scheme `{other}`"))),
        };
        let (host, port) = if let Some(r) = rest.strip_prefix('[') {
            let (h, p) = r.split_once("]:").ok_or_else(|| err("bad [IPv6]:PORT"))?;
            (h.to_string(), p)
        } else {
            let (h, p) = rest.rsplit_once(':').ok_or_else(|| err("no port"))?;
            (h.to_string(), p)
        };
        let port: u16 = port
            .parse()
            .map_err(|_| err("port is not a number 0-65535"))?;
        // MAVSDK writes `udpin://:14540` for "any address".
        let host = if host.is_empty() {
            match kind {
                Kind::UdpIn | Kind::TcpIn => "0.0.0.0".to_string(),
                _ => return Err(err("an outgoing endpoint needs a host")),
            }
        } else {
            host
        };
        if port == 0 && matches!(kind, Kind::UdpOut | Kind::TcpOut) {
            return Err(err("an outgoing endpoint needs a non-zero port"));
        }
        let (pack, rest) = pack_option(query.unwrap_or("")).map_err(|e| err(&e))?;
        let (signing, rest) = signing_options(&rest).map_err(|e| err(&e))?;
        let tcp = matches!(kind, Kind::TcpIn | Kind::TcpOut);
        if pack && tcp {
            return Err(err(
                "`pack=on` is for UDP endpoints only (TCP is a byte stream)",
            ));
        }
        let faults = if rest.is_empty() {
            None
        } else {
            if tcp {
                return Err(err(
                    "fault injection (`?loss=...`) is for UDP endpoints only",
                ));
            }
            Some(crate::mav::faults::FaultSpec::parse(&rest).map_err(|e| err(&e))?)
        };
        Ok(EndpointUrl {
            kind,
            host,
            port,
            faults,
            signing,
            pack,
        })
    }
}

/// One line telling a user how a ground station reaches this endpoint.
pub fn connect_hint(u: &EndpointUrl) -> String {
    match u.kind {
        Kind::UdpOut => format!(
            "sending to {}; QGroundControl listens there by default (UDP {}), or `mavproxy.py --master=udpin:0.0.0.0:{}`, pymavlink `udpin:0.0.0.0:{}`",
            u.addr(), u.port, u.port, u.port
        ),
        Kind::UdpIn => format!(
            "listening; connect with `mavproxy.py --master=udpout:{}:{}`, pymavlink `udpout:{}:{}`, MAVSDK `udpout://{}:{}`",
            loopback_if_any(&u.host), u.port, loopback_if_any(&u.host), u.port, loopback_if_any(&u.host), u.port
        ),
        Kind::TcpIn => format!(
            "listening; connect with `mavproxy.py --master=tcp:{}:{}`, MAVSDK `tcp://{}:{}`, QGroundControl TCP link",
            loopback_if_any(&u.host), u.port, loopback_if_any(&u.host), u.port
        ),
        Kind::TcpOut => format!("connecting to {} (retrying until a server listens there)", u.addr()),
    }
}

fn loopback_if_any(h: &str) -> &str {
    if h == "0.0.0.0" || h == "::" {
        "127.0.0.1"
    } else {
        h
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_styles() {
        for (s, k, h, p) in [
            ("udpin:0.0.0.0:14550", Kind::UdpIn, "0.0.0.0", 14550),
            ("udpin://127.0.0.1:14540", Kind::UdpIn, "127.0.0.1", 14540),
            ("udpout:127.0.0.1:14550", Kind::UdpOut, "127.0.0.1", 14550),
            ("udpout://localhost:14550", Kind::UdpOut, "localhost", 14550),
            ("tcpin:0.0.0.0:5760", Kind::TcpIn, "0.0.0.0", 5760),
            ("tcp:127.0.0.1:5760", Kind::TcpOut, "127.0.0.1", 5760),
            ("tcpout://127.0.0.1:5760", Kind::TcpOut, "127.0.0.1", 5760),
            ("udp://:14540", Kind::UdpIn, "0.0.0.0", 14540),
            ("udpin:[::1]:14550", Kind::UdpIn, "::1", 14550),
        ] {
            let u: EndpointUrl = s.parse().unwrap();
            assert_eq!((u.kind, u.host.as_str(), u.port), (k, h, p), "{s}");
        }
        assert_eq!(
            "udpin:[::1]:1".parse::<EndpointUrl>().unwrap().addr(),
            "[::1]:1"
        );
    }

    #[test]
    fn errors_name_the_url() {
        for s in [
            "serial:/dev/tty",
            "udpout:14550",
            "udpin:host:99999",
            "udpout::14550",
            "nothing",
        ] {
            let e = s.parse::<EndpointUrl>().unwrap_err();
            assert!(e.to_string().contains(s), "{e}");
        }
    }

    #[test]
    fn pack_is_a_udp_option_that_round_trips() {
        let u: EndpointUrl = "udpout:127.0.0.1:14550?pack=on".parse().unwrap();
        assert!(u.pack && u.faults.is_none());
        assert_eq!(u.to_string(), "udpout:127.0.0.1:14550?pack=on");
        assert_eq!(u.to_string().parse::<EndpointUrl>().unwrap(), u);
        let u: EndpointUrl = "udpin:0.0.0.0:14550?pack=off&loss=0.1".parse().unwrap();
        assert!(!u.pack && u.faults.is_some());
        assert!(
            !"udpout:127.0.0.1:14550"
                .parse::<EndpointUrl>()
                .unwrap()
                .pack
        );
        for bad in [
            "udpout:127.0.0.1:14550?pack=yes",
            "tcpout:127.0.0.1:5760?pack=on",
        ] {
            let e = bad.parse::<EndpointUrl>().unwrap_err();
            assert!(e.to_string().contains("pack"), "{e}");
        }
    }
}
