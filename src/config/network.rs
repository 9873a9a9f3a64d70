//! MAVLink networks: one process carries several, as Skybrush does for
//! shows of more than 250 drones. Each network has its own endpoints and
//! its own system-id space, and the router never crosses networks. The
//! swarm's vehicles (and so its groups and its spawn grid) are one list;
//! the networks take consecutive runs of it.
//!
//! Without `[[network]]` tables a swarm of up to [`NETWORK_MAX`] vehicles
//! is one network on `link.endpoints`; a larger one is split into networks
//! of [`NETWORK_MAX`], network k (from 0) on every configured endpoint with
//! its port plus k (port 0, "any free port", stays 0) and system ids from
//! `swarm.sysid_base`.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::sitl::{KeyProblem, SitlConfig};
use crate::mav::url::{EndpointUrl, Kind};

/// The most vehicles a network takes when the swarm is split
/// automatically (Skybrush's default network size): system ids 1..=250
/// leave room for ground stations and companions (255, 254, ...).
pub const NETWORK_MAX: usize = 250;

/// One `[[network]]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkSection {
    pub vehicles: usize,
    #[serde(default = "first_sysid")]
    pub sysid_base: u8,
    /// Its endpoints; none: every `link.endpoints` with its port plus the
    /// network's index.
    #[serde(default)]
    pub endpoints: Vec<String>,
}

fn first_sysid() -> u8 {
    1
}

/// One network, resolved.
#[derive(Debug, Clone, PartialEq)]
pub struct NetworkPlan {
    /// Swarm index of its first vehicle.
    pub first: usize,
    pub vehicles: usize,
    pub sysid_base: u8,
    /// As written (key files not read yet).
    pub endpoints: Vec<String>,
    /// The key its endpoints came from, for errors.
    pub endpoints_key: String,
}

impl NetworkPlan {
    pub fn last_sysid(&self) -> usize {
        self.sysid_base as usize + self.vehicles - 1
    }
}

/// `u` for network `k`: its port plus k (0 stays 0).
pub fn shifted(u: &EndpointUrl, k: usize) -> Result<EndpointUrl, String> {
    let mut v = u.clone();
    if u.port != 0 {
        v.port = u16::try_from(u.port as usize + k)
            .map_err(|_| format!("{u}: port {} plus network {k} is past 65535", u.port))?;
    }
    Ok(v)
}

fn parses(text: &str) -> bool {
    text.parse::<EndpointUrl>().is_ok()
}

/// The endpoint text of `u` moved to network `k`'s port.
fn shifted_text(text: &str, k: usize) -> Result<String, String> {
    let u: EndpointUrl = text
        .parse()
        .map_err(|e: crate::mav::url::UrlError| e.to_string())?;
    if k == 0 || u.port == 0 {
        return Ok(text.to_string());
    }
    let v = shifted(&u, k)?;
    // Replace the last `:PORT` before any query, keeping the rest as written.
    let (head, query) = match text.split_once('?') {
        Some((h, q)) => (h, Some(q)),
        None => (text, None),
    };
    let cut = head.rfind(':').unwrap_or(head.len());
    let mut out = format!("{}:{}", &head[..cut], v.port);
    if let Some(q) = query {
        out.push('?');
        out.push_str(q);
    }
    Ok(out)
}

/// The swarm's networks, or what is wrong as (`key`, why).
pub fn plan(cfg: &SitlConfig) -> Result<Vec<NetworkPlan>, Vec<KeyProblem>> {
    let s = &cfg.swarm;
    let mut errs = vec![];
    let mut nets = vec![];
    if cfg.network.is_empty() {
        let per = if s.vehicles > NETWORK_MAX {
            NETWORK_MAX
        } else {
            s.vehicles.max(1)
        };
        let count = s.vehicles.div_ceil(per).max(1);
        for k in 0..count {
            let mut endpoints = vec![];
            // One that does not parse is reported once, by the link checks.
            for e in cfg.link.endpoints.iter().filter(|e| parses(e)) {
                match shifted_text(e, k) {
                    Ok(t) => endpoints.push(t),
                    Err(m) => errs.push(("link.endpoints".to_string(), m)),
                }
            }
            nets.push(NetworkPlan {
                first: k * per,
                vehicles: per.min(s.vehicles - (k * per).min(s.vehicles)),
                sysid_base: s.sysid_base,
                endpoints,
                endpoints_key: "link.endpoints".into(),
            });
        }
    } else {
        let mut first = 0;
        for (k, n) in cfg.network.iter().enumerate() {
            let table = format!("network[{k}]");
            if n.vehicles == 0 {
                errs.push((
                    format!("{table}.vehicles"),
                    "a network needs at least one vehicle".into(),
                ));
            } else if n.sysid_base == 0 || n.sysid_base as usize + n.vehicles - 1 > 254 {
                errs.push((
                    format!("{table}.vehicles"),
                    format!(
                        "{} vehicles from system id {} do not fit in 1..=254 (a network holds at most 254)",
                        n.vehicles, n.sysid_base
                    ),
                ));
            }
            let (endpoints, key) = if n.endpoints.is_empty() {
                let mut v = vec![];
                for e in cfg.link.endpoints.iter().filter(|e| parses(e)) {
                    match shifted_text(e, k) {
                        Ok(t) => v.push(t),
                        Err(m) => errs.push((format!("{table}.endpoints"), m)),
                    }
                }
                (v, "link.endpoints".to_string())
            } else {
                for e in &n.endpoints {
                    if let Err(x) = e.parse::<EndpointUrl>() {
                        errs.push((format!("{table}.endpoints"), x.to_string()));
                    }
                }
                (n.endpoints.clone(), format!("{table}.endpoints"))
            };
            nets.push(NetworkPlan {
                first,
                vehicles: n.vehicles,
                sysid_base: n.sysid_base,
                endpoints,
                endpoints_key: key,
            });
            first += n.vehicles;
        }
        if first != s.vehicles {
            errs.push((
                "network[0].vehicles".into(),
                format!(
                    "the networks hold {first} vehicles but the swarm has {} (swarm.vehicles or --vehicles)",
                    s.vehicles
                ),
            ));
        }
    }
    errs.extend(shared_ports(&nets));
    if errs.is_empty() {
        Ok(nets)
    } else {
        Err(errs)
    }
}

/// Two networks on one port would be one network to whatever is on the
/// other side: a ground station there could not tell their vehicles apart
/// where their system ids overlap.
fn shared_ports(nets: &[NetworkPlan]) -> Vec<KeyProblem> {
    let mut owner: BTreeMap<(bool, bool, String, u16), usize> = BTreeMap::new();
    let mut errs = vec![];
    for (k, n) in nets.iter().enumerate() {
        for e in &n.endpoints {
            let Ok(u) = e.parse::<EndpointUrl>() else {
                continue;
            };
            if u.port == 0 {
                continue;
            }
            let tcp = matches!(u.kind, Kind::TcpIn | Kind::TcpOut);
            let listens = matches!(u.kind, Kind::UdpIn | Kind::TcpIn);
            // A listening port is the machine's; an outgoing one is the peer's.
            let host = if listens {
                String::new()
            } else {
                u.host.clone()
            };
            match owner.get(&(tcp, listens, host.clone(), u.port)) {
                Some(&j) if j != k => {
                    let m = &nets[j];
                    let overlap = m.sysid_base as usize <= n.last_sysid()
                        && n.sysid_base as usize <= m.last_sysid();
                    errs.push((
                        n.endpoints_key.clone(),
                        format!(
                            "networks {j} and {k} both use {} port {}{}",
                            if tcp { "TCP" } else { "UDP" },
                            u.port,
                            if overlap {
                                format!(
                                    ", and their system ids {}..={} and {}..={} overlap",
                                    m.sysid_base,
                                    m.last_sysid(),
                                    n.sysid_base,
                                    n.last_sysid()
                                )
                            } else {
                                String::new()
                            }
                        ),
                    ));
                }
                Some(_) => {}
                None => {
                    owner.insert((tcp, listens, host, u.port), k);
                }
            }
        }
    }
    errs
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(text: &str) -> Result<SitlConfig, String> {
        SitlConfig::from_toml_str("n.toml", text).map_err(|e| e.to_string())
    }

    #[test]
    fn a_large_swarm_splits_into_networks_of_250_on_shifted_ports() {
        let c = cfg("[swarm]\nvehicles = 1000\n[link]\nendpoints = [\"udpin:0.0.0.0:14550\", \"tcpin:127.0.0.1:5760?signing=sign&passphrase=x\", \"udpin:127.0.0.1:0\"]\n").unwrap();
        let n = plan(&c).unwrap();
        assert_eq!(n.len(), 4);
        for (k, net) in n.iter().enumerate() {
            assert_eq!((net.first, net.vehicles, net.sysid_base), (k * 250, 250, 1));
            assert_eq!(
                net.endpoints,
                vec![
                    format!("udpin:0.0.0.0:{}", 14550 + k),
                    format!("tcpin:127.0.0.1:{}?signing=sign&passphrase=x", 5760 + k),
                    "udpin:127.0.0.1:0".to_string()
                ]
            );
        }
        let c = cfg("[swarm]\nvehicles = 251\n").unwrap();
        let n = plan(&c).unwrap();
        assert_eq!(
            n.iter().map(|x| (x.first, x.vehicles)).collect::<Vec<_>>(),
            [(0, 250), (250, 1)]
        );
        let c = cfg("[swarm]\nvehicles = 7\n").unwrap();
        assert_eq!(plan(&c).unwrap().len(), 1);
    }

    #[test]
    fn explicit_networks_and_their_errors() {
        let ok = cfg("[swarm]\nvehicles = 300\n[[network]]\nvehicles = 200\n[[network]]\nvehicles = 100\nsysid_base = 101\nendpoints = [\"udpout:10.0.0.2:14550\"]\n").unwrap();
        let n = plan(&ok).unwrap();
        assert_eq!(
            (n[1].first, n[1].sysid_base, n[1].last_sysid()),
            (200, 101, 200)
        );
        assert_eq!(n[0].endpoints, vec!["udpout:127.0.0.1:14550".to_string()]);
        let e = cfg(
            "[swarm]\nvehicles = 300\n[[network]]\nvehicles = 0\n[[network]]\nvehicles = 255\n",
        )
        .unwrap_err();
        assert!(
            e.contains("n.toml:4")
                && e.contains("network[0].vehicles")
                && e.contains("at least one"),
            "{e}"
        );
        assert!(
            e.contains("n.toml:6")
                && e.contains("network[1].vehicles")
                && e.contains("at most 254"),
            "{e}"
        );
        assert!(e.contains("hold 255 vehicles but the swarm has 300"), "{e}");
        let e = cfg("[swarm]\nvehicles = 20\n[[network]]\nvehicles = 10\nendpoints = [\"udpin:0.0.0.0:14550\"]\n[[network]]\nvehicles = 10\nendpoints = [\"udpin:127.0.0.1:14550\"]\n")
            .unwrap_err();
        assert!(
            e.contains("n.toml:8") && e.contains("network[1].endpoints"),
            "{e}"
        );
        assert!(e.contains("networks 0 and 1 both use UDP port 14550, and their system ids 1..=10 and 1..=10 overlap"), "{e}");
    }

    #[test]
    fn a_shifted_port_past_65535_is_refused() {
        let e = cfg("[swarm]\nvehicles = 600\n[link]\nendpoints = [\"udpin:0.0.0.0:65535\"]\n")
            .unwrap_err();
        assert!(
            e.contains("link.endpoints") && e.contains("past 65535"),
            "{e}"
        );
    }
}
