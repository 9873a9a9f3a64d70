//! The commands that fly: `sitl` (the simulated swarm), `agent` (the
//! companion for an external autopilot) and `ping`.

use std::path::Path;
use std::sync::Arc;

use crate::app::cli::*;
use crate::core::diag::SourceErrors;
use crate::service::files;

/// Compiles `swarmgate sitl`'s file and flags into the options the
/// service runs with (stage two of the parse): one plan, then the checks
/// that need loaded files, every error at once before anything binds a
/// socket, each naming its flag or its file, line and key.
pub fn sitl_options(a: &SitlArgs) -> Result<crate::service::SitlOptions, CliError> {
    use crate::config::sitl::{flag_error, SitlConfig, SitlFlags, EMBEDDED_SITL_CONFIG};
    let (origin, text) = match &a.config {
        Some(p) => files::read_text(p)?,
        None => (
            "<embedded>/config/sitl.toml".to_string(),
            EMBEDDED_SITL_CONFIG.to_string(),
        ),
    };
    let flags = SitlFlags {
        vehicles: a.vehicles,
        sysid_base: a.sysid_base,
        flavour: a.flavour.clone(),
        sensor: a.sensor,
        formation: a.formation.clone(),
        home: a.home.clone(),
        speedup: a.speedup,
        lockstep: a.lockstep,
        external: a.external,
        endpoints: a.endpoints.clone(),
        rates: a.rates.clone(),
        model: a.model.as_ref().map(|p| p.display().to_string()),
        rollout: a.rollout_horizon,
        rollout_vehicles: a.rollout_vehicles,
        duration: a.duration,
        groups: a.groups.clone(),
    };
    let (plan, mut errs) = SitlConfig::compile_partial(&origin, &text, &flags)?;
    let cfg = &plan.config;
    let networks = network_options(&plan, &mut errs);
    let endpoints = networks
        .first()
        .map(|n| n.endpoints.clone())
        .unwrap_or_default();
    let sensor = cfg.swarm.sensor;
    let model = if cfg.swarm.model.is_empty() {
        Some(crate::learn::shipped_model(sensor).map_err(|e| CliError::Runtime(e.into()))?)
    } else {
        match files::load_model(Path::new(&cfg.swarm.model)) {
            Ok(m) => Some(m),
            Err(e) => {
                errs.push(plan.error("swarm.model", e.to_string()));
                None
            }
        }
    };
    if let Some(m) = &model {
        if m.info.obs.sensor != sensor {
            let msg = format!(
                "model {} is for the {} sensor, but the swarm is configured for {}",
                if cfg.swarm.model.is_empty() {
                    "<shipped>"
                } else {
                    &cfg.swarm.model
                },
                m.info.obs.sensor,
                sensor
            );
            // Blame the model when it was chosen, else the sensor.
            let key = if cfg.swarm.model.is_empty() {
                "swarm.sensor"
            } else {
                "swarm.model"
            };
            errs.push(plan.error(key, msg));
        }
    }
    let library = match files::sitl_library(a.source.formations.as_deref()) {
        Ok(l) => Some(l),
        Err(files::LoadError::Source(e)) => {
            errs.extend(e.0);
            None
        }
        Err(e) => {
            errs.push(flag_error("--formations", e.to_string()));
            None
        }
    };
    if let Some(l) = &library {
        if let Err(e) = cfg.seats(l) {
            errs.extend(e.into_iter().map(|(key, msg)| plan.error(&key, msg)));
        }
    }
    let state_dir = match &a.state {
        Some(d) => match std::fs::create_dir_all(d) {
            Ok(()) => Some(d.clone()),
            Err(e) => {
                errs.push(flag_error("--state", format!("{}: {e}", d.display())));
                None
            }
        },
        None => None,
    };
    let (Some(model), Some(library), true) = (model, library, errs.is_empty()) else {
        return Err(CliError::Config(SourceErrors(errs)));
    };
    Ok(crate::service::SitlOptions {
        config: plan.config,
        endpoints,
        networks,
        epoch_unix_us: None,
        model,
        library: Arc::new(library),
        tlog: a.tlog.clone(),
        demo: a.demo,
        duration: a.duration,
        state_dir,
    })
}

/// The plan's networks with their endpoints opened as files (key files
/// read); what cannot be read joins `errs` at its key.
fn network_options(
    plan: &crate::config::sitl::SitlPlan,
    errs: &mut Vec<crate::core::diag::SourceError>,
) -> Vec<crate::service::NetworkOptions> {
    let endpoint = |e: &str, key: &str, errs: &mut Vec<_>| match files::endpoint(e) {
        Ok(u) => Some(u),
        // Syntax errors were reported by the plan; this is the key file.
        Err(x) if e.parse::<crate::mav::url::EndpointUrl>().is_ok() => {
            errs.push(plan.error(key, x.to_string()));
            None
        }
        Err(_) => None,
    };
    let Ok(nets) = crate::config::network::plan(&plan.config) else {
        return vec![];
    };
    nets.into_iter()
        .map(|n| crate::service::NetworkOptions {
            first: n.first,
            vehicles: n.vehicles,
            sysid_base: n.sysid_base,
            endpoints: (n.endpoints.iter())
                .filter_map(|e| endpoint(e, &n.endpoints_key, errs))
                .collect(),
        })
        .collect()
}

pub(super) fn sitl_cmd(a: SitlArgs) -> Result<(), CliError> {
    let o = sitl_options(&a)?;
    let s = &o.config.swarm;
    let nets = o.network_options();
    eprintln!(
        "swarmgate sitl: {} vehicles on {} MAVLink network{}, {:?} flavour, {} sensor, formation mode flies `{}`",
        s.vehicles,
        nets.len(),
        if nets.len() == 1 { "" } else { "s" },
        s.flavour,
        s.sensor,
        s.formation
    );
    for (k, n) in nets.iter().enumerate() {
        eprintln!(
            "  network {k}: vehicles {}..={} of the swarm, system ids {}..={}",
            n.first + 1,
            n.first + n.vehicles,
            n.sysid_base,
            n.sysid_base as usize + n.vehicles - 1
        );
        for e in &n.endpoints {
            eprintln!("    endpoint {e}: {}", crate::mav::url::connect_hint(e));
        }
    }
    let clock = if o.config.clock.lockstep {
        "lockstep (as fast as possible)".to_string()
    } else {
        format!("{}x real time", o.config.clock.speedup)
    };
    let horizon = s.rollout_flown();
    if s.control == crate::config::sitl::Control::External {
        eprintln!("  agents: none (external setpoints)");
    } else if horizon > 0.0 {
        eprintln!(
            "  agents: decision-time rollouts over {horizon} s (2 candidates, each also held)"
        );
    } else if s.rollout > 0.0 {
        eprintln!(
            "  agents: greedy ({} vehicles is above --rollout-vehicles {})",
            s.vehicles, s.rollout_vehicles
        );
    } else {
        eprintln!("  agents: greedy");
    }
    eprintln!("  clock: {clock}; stop with Ctrl-C");
    // At real time one thread carries the hub and its sockets: a second
    // thread only adds a wake-up across threads per batch of frames, which
    // cost a quarter of the CPU at 250 vehicles (measured). Run faster than
    // real time, the sockets' work beside the simulation's is worth it.
    let mut rt = if o.config.clock.lockstep || o.config.clock.speedup > 1.0 {
        let mut b = tokio::runtime::Builder::new_multi_thread();
        b.worker_threads(2);
        b
    } else {
        tokio::runtime::Builder::new_current_thread()
    };
    let rt = rt
        .enable_all()
        .build()
        .map_err(|e| CliError::Runtime(e.into()))?;
    let report = rt
        .block_on(crate::service::run(
            o,
            crate::service::shutdown_signal(),
            None,
        ))
        .map_err(CliError::Runtime)?;
    let mean = report.slot_errors.iter().sum::<f64>() / report.slot_errors.len().max(1) as f64;
    eprintln!(
        "swarmgate sitl: stopped after {:.1} s of simulation ({:.1} s wall, {} steps); mean distance to slot {:.2} m",
        report.sim_time, report.wall_time, report.steps, mean
    );
    Ok(())
}

pub(super) fn agent_cmd(a: AgentArgs) -> Result<(), CliError> {
    let url = files::endpoint(&a.endpoint)
        .map_err(|e: crate::mav::url::UrlError| CliError::Usage(e.to_string()))?;
    let model = match &a.model {
        Some(p) => files::load_model(p).map_err(|e| CliError::Usage(e.to_string()))?,
        None => crate::learn::shipped_model(a.sensor).map_err(|e| CliError::Runtime(e.into()))?,
    };
    if model.info.obs.sensor != a.sensor {
        return Err(CliError::Usage(format!(
            "the model is for the {} sensor, not {} (--sensor)",
            model.info.obs.sensor, a.sensor
        )));
    }
    let library = sitl_library(&a.source)?;
    let f = library.get(&a.formation).cloned().ok_or_else(|| {
        CliError::Usage(format!(
            "formation `{}` is not in the library (known: {})",
            a.formation,
            library.names().join(", ")
        ))
    })?;
    let library = std::sync::Arc::new(library);
    let mut links = Vec::new();
    for (k, &sysid) in a.sysids.iter().enumerate() {
        let slot = a
            .slot
            .map(|s| s + k)
            .unwrap_or((sysid as usize).saturating_sub(1));
        if sysid == 0 || slot >= f.vehicles {
            return Err(CliError::Usage(format!(
                "--sysid {sysid}: slot {slot} is not in `{}` ({} slots)",
                f.name, f.vehicles
            )));
        }
        links.push(crate::mav::companion::AgentLink::new(
            sysid,
            library.clone(),
            f.clone(),
            slot,
            &model,
            a.start,
        ));
    }
    eprintln!(
        "swarmgate agent: flying system ids {:?} in `{}` through {url}",
        a.sysids, f.name
    );
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| CliError::Runtime(e.into()))?;
    if let Some(dir) = &a.state {
        std::fs::create_dir_all(dir)
            .map_err(|e| CliError::Usage(format!("--state {}: {e}", dir.display())))?;
        crate::service::companion::restore(dir, &mut links).map_err(CliError::Runtime)?;
    }
    rt.block_on(crate::service::companion::run(
        url,
        links,
        a.state.clone(),
        crate::service::shutdown_signal(),
    ))
    .map_err(CliError::Runtime)
}

pub(super) fn ping_cmd(a: PingArgs) -> Result<(), CliError> {
    let url = files::endpoint(&a.url)
        .map_err(|e: crate::mav::url::UrlError| CliError::Usage(e.to_string()))?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| CliError::Runtime(e.into()))?;
    let heard = rt
        .block_on(crate::service::companion::ping(
            url.clone(),
            a.systems,
            std::time::Duration::from_secs_f64(a.timeout.max(0.0)),
        ))
        .map_err(CliError::Runtime)?;
    if heard.len() < a.systems {
        return Err(CliError::Runtime(anyhow::anyhow!(
            "{url}: heard {} of {} systems within {} s: {:?}",
            heard.len(),
            a.systems,
            a.timeout,
            heard
        )));
    }
    println!("{url}: heard systems {heard:?}");
    Ok(())
}
