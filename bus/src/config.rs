//! The parts of the robot's TOML config every process reads: the robot's name and how to join
//! its zenoh session. Other sections of the same file belong to other crates and are ignored
//! here; unknown keys inside `[zenoh]` are errors.
//!
//! ```toml
//! [robot]
//! name = "bimanual_ur5"
//!
//! [zenoh]
//! mode = "peer"                          # or "client" (through a zenoh router)
//! listen = ["tcp/0.0.0.0:7447"]          # where this process accepts links
//! connect = ["tcp/192.168.1.20:7447"]    # whom it links to
//! multicast_scouting = false             # discovery on the LAN; off unless asked
//! [zenoh.overrides]                      # any zenoh setting, as JSON5, by its path
//! "transport/link/tls/close_link_on_expiration" = 'true'
//! ```
//!
//! `tls/` endpoints need `[zenoh.tls]` (certificates, mutual TLS); `[zenoh.access]` limits who
//! may publish what: see [`crate::security`].

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use vca_protocol::Keys;

use crate::error::ConfigError;
use crate::security::{AccessSection, TlsSection, program_name};

/// How the process joins the zenoh network.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Links directly to the other processes (default; no router needed on a LAN).
    #[default]
    Peer,
    /// Links to a zenoh router only (`connect` names it).
    Client,
}

/// The `[zenoh]` section.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZenohSection {
    /// Peer (default) or client.
    #[serde(default)]
    pub mode: Mode,
    /// Endpoints to listen on, e.g. `tcp/0.0.0.0:7447`, `tls/0.0.0.0:7448`.
    #[serde(default)]
    pub listen: Vec<String>,
    /// Endpoints to connect to. Required in client mode.
    #[serde(default)]
    pub connect: Vec<String>,
    /// Multicast scouting (automatic discovery on the LAN). Off by default: a robot's processes
    /// should find each other by configuration, not by whoever answers on the network.
    #[serde(default)]
    pub multicast_scouting: bool,
    /// Raw zenoh settings (path -> JSON5 value), applied last, e.g. TLS certificates.
    #[serde(default)]
    pub overrides: BTreeMap<String, String>,
    /// TLS and mutual TLS on `tls/` endpoints (required by them).
    #[serde(default)]
    pub tls: Option<TlsSection>,
    /// Access control: who may publish on the keys that move the robot (off by default).
    #[serde(default)]
    pub access: AccessSection,
}

impl Default for ZenohSection {
    fn default() -> Self {
        ZenohSection {
            mode: Mode::Peer,
            listen: Vec::new(),
            connect: Vec::new(),
            multicast_scouting: false,
            overrides: BTreeMap::new(),
            tls: None,
            access: AccessSection::default(),
        }
    }
}

#[derive(Debug, Deserialize)]
struct RobotSection {
    name: String,
}

#[derive(Debug, Deserialize)]
struct File {
    robot: RobotSection,
    #[serde(default)]
    zenoh: ZenohSection,
}

/// What a process needs to join the robot's bus.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BusConfig {
    /// Key expressions of the robot named in `[robot] name`.
    pub keys: Keys,
    /// The `[zenoh]` section.
    pub zenoh: ZenohSection,
    /// File the config came from (for messages; relative TLS paths start at its folder).
    pub origin: Option<PathBuf>,
    /// The program's name, which picks its certificate in `[zenoh.tls.identities]` (default:
    /// the running executable's file name, e.g. `vca-rt`).
    pub program: String,
}

impl BusConfig {
    /// Makes this process join a running system instead of owning the config's endpoints: it
    /// connects to the config's listen endpoints (where rt-core, which owns them, listens) and
    /// listens on an ephemeral loopback port itself, so that the processes that joined before
    /// learn of it (zenoh's gossip) and link to it directly. What every process but rt-core
    /// does on one machine: the CLIs, vca-sim-scene, vca-record.
    pub fn join_running(&mut self) {
        self.zenoh.connect = std::mem::take(&mut self.zenoh.listen);
        self.zenoh.listen = vec!["tcp/127.0.0.1:0".into()];
    }

    /// Replaces the config's endpoints with `connect` and `listen` where they are given
    /// (command-line overrides: `--connect`, `--listen`); an empty list keeps the config's.
    pub fn override_endpoints(&mut self, connect: &[String], listen: &[String]) {
        if !connect.is_empty() {
            self.zenoh.connect = connect.to_vec();
        }
        if !listen.is_empty() {
            self.zenoh.listen = listen.to_vec();
        }
    }

    /// Reads and checks the config file at `path`.
    pub fn load(path: &Path) -> Result<BusConfig, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read {
            path: path.to_owned(),
            source: e,
        })?;
        Self::parse(&text, Some(path))
    }

    /// Parses and checks config text; `origin` names its file in errors.
    pub fn parse(text: &str, origin: Option<&Path>) -> Result<BusConfig, ConfigError> {
        let file_name = || {
            origin
                .map(|p| p.display().to_string())
                .unwrap_or_else(|| "<config>".into())
        };
        let file: File = toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: file_name(),
            message: e.to_string(),
        })?;
        let keys = Keys::new(&file.robot.name).map_err(|e| ConfigError::Invalid {
            file: file_name(),
            field: "robot.name",
            message: e.to_string(),
        })?;
        let cfg = BusConfig {
            keys,
            zenoh: file.zenoh,
            origin: origin.map(Path::to_owned),
            program: program_name(),
        };
        cfg.check()
            .map_err(|(field, message)| ConfigError::Invalid {
                file: file_name(),
                field,
                message,
            })?;
        Ok(cfg)
    }

    /// A peer on loopback only, for tests and single-machine tools: listens on `listen` and
    /// connects to `connect`.
    pub fn loopback(
        robot: &str,
        listen: &[String],
        connect: &[String],
    ) -> Result<BusConfig, ConfigError> {
        let keys = Keys::new(robot).map_err(|e| ConfigError::Invalid {
            file: "<loopback>".into(),
            field: "robot.name",
            message: e.to_string(),
        })?;
        Ok(BusConfig {
            keys,
            zenoh: ZenohSection {
                listen: listen.to_vec(),
                connect: connect.to_vec(),
                ..ZenohSection::default()
            },
            origin: None,
            program: program_name(),
        })
    }

    /// The same config with TLS: `tls` as `[zenoh.tls]` (relative paths from the current
    /// folder unless the config has a file), for tests and tools.
    pub fn with_tls(mut self, tls: TlsSection) -> BusConfig {
        self.zenoh.tls = Some(tls);
        self
    }

    /// The folder relative paths of the config start at.
    pub fn base_dir(&self) -> PathBuf {
        self.origin
            .as_ref()
            .and_then(|p| p.parent())
            .map(Path::to_owned)
            .unwrap_or_default()
    }

    /// Checks the TLS and access sections against the current endpoints (after a program
    /// changed them): certificate files readable, a certificate where one is needed. Run by
    /// [`BusConfig::parse`]; `Bus::open` runs it again.
    pub fn check_security(&self) -> Result<(), ConfigError> {
        self.check_security_fields()
            .map_err(|(field, message)| ConfigError::Invalid {
                file: self.file_name(),
                field,
                message,
            })
    }

    fn file_name(&self) -> String {
        self.origin
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| "<config>".into())
    }

    fn check_security_fields(&self) -> Result<(), (&'static str, String)> {
        let is_tls = |ep: &String| ep.starts_with("tls/");
        let listens_tls = self.zenoh.listen.iter().any(is_tls);
        let uses_tls = listens_tls || self.zenoh.connect.iter().any(is_tls);
        match &self.zenoh.tls {
            None if uses_tls => {
                return Err((
                    "zenoh.tls",
                    "a tls/ endpoint needs [zenoh.tls] (root_ca_certificate, certificate, \
                     private_key)"
                        .into(),
                ));
            }
            None => {}
            Some(t) => t.check(&self.program, listens_tls, &self.base_dir())?,
        }
        self.zenoh.access.check(self.zenoh.tls.as_ref())
    }

    /// The zenoh configuration this describes.
    pub fn to_zenoh(&self) -> Result<zenoh::Config, ConfigError> {
        let file = self
            .origin
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| "<config>".into());
        let invalid = |field: &'static str, e: zenoh::Error| ConfigError::Invalid {
            file: file.clone(),
            field,
            message: e.to_string(),
        };
        let json_list = |v: &[String]| {
            let quoted: Vec<String> = v.iter().map(|s| format!("{s:?}")).collect();
            format!("[{}]", quoted.join(","))
        };
        let mut c = zenoh::Config::default();
        let mode = match self.zenoh.mode {
            Mode::Peer => "\"peer\"",
            Mode::Client => "\"client\"",
        };
        c.insert_json5("mode", mode)
            .map_err(|e| invalid("zenoh.mode", e))?;
        c.insert_json5("listen/endpoints", &json_list(&self.zenoh.listen))
            .map_err(|e| invalid("zenoh.listen", e))?;
        c.insert_json5("connect/endpoints", &json_list(&self.zenoh.connect))
            .map_err(|e| invalid("zenoh.connect", e))?;
        let scouting = if self.zenoh.multicast_scouting {
            "true"
        } else {
            "false"
        };
        c.insert_json5("scouting/multicast/enabled", scouting)
            .map_err(|e| invalid("zenoh.multicast_scouting", e))?;
        if let Some(tls) = &self.zenoh.tls {
            for (path, value) in tls.zenoh_settings(&self.program, &self.base_dir()) {
                c.insert_json5(path, &value)
                    .map_err(|e| invalid("zenoh.tls", e))?;
            }
        }
        if self.zenoh.access.enabled {
            let rules = match &self.zenoh.access.file {
                Some(f) => {
                    let path = self.base_dir().join(f);
                    std::fs::read_to_string(&path).map_err(|e| ConfigError::Invalid {
                        file: file.clone(),
                        field: "zenoh.access.file",
                        message: format!("cannot read {}: {e}", path.display()),
                    })?
                }
                None => self.zenoh.access.generated_rules(&self.keys).to_string(),
            };
            c.insert_json5("access_control", &rules)
                .map_err(|e| invalid("zenoh.access", e))?;
        }
        for (path, value) in &self.zenoh.overrides {
            c.insert_json5(path, value)
                .map_err(|e| invalid("zenoh.overrides", e))?;
        }
        Ok(c)
    }

    fn check(&self) -> Result<(), (&'static str, String)> {
        if self.zenoh.mode == Mode::Client && self.zenoh.connect.is_empty() {
            return Err((
                "zenoh.connect",
                "client mode needs the router's endpoint in zenoh.connect".into(),
            ));
        }
        for (field, list) in [
            ("zenoh.listen", &self.zenoh.listen),
            ("zenoh.connect", &self.zenoh.connect),
        ] {
            for ep in list {
                if let Err(e) = ep.parse::<zenoh::config::EndPoint>() {
                    return Err((field, format!("{ep:?} is not a zenoh endpoint: {e}")));
                }
            }
        }
        if !self.zenoh.multicast_scouting
            && self.zenoh.listen.is_empty()
            && self.zenoh.connect.is_empty()
        {
            return Err((
                "zenoh",
                "no listen or connect endpoint and multicast scouting off: this process could \
                 reach no one"
                    .into(),
            ));
        }
        self.check_security_fields()?;
        self.to_zenoh().map(|_| ()).map_err(|e| match e {
            ConfigError::Invalid { field, message, .. } => (field, message),
            other => ("zenoh", other.to_string()),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
        [robot]
        name = "bimanual_ur5"
        other_crates_fields = 3

        [zenoh]
        listen = ["tcp/127.0.0.1:7447"]

        [rt]
        servo_rate_hz = 250
    "#;

    #[test]
    fn parses_the_shared_file_ignoring_other_sections() {
        let c = BusConfig::parse(GOOD, None).unwrap();
        assert_eq!(c.keys.robot(), "bimanual_ur5");
        assert_eq!(c.zenoh.mode, Mode::Peer);
        assert!(!c.zenoh.multicast_scouting);
        c.to_zenoh().unwrap();
    }

    fn err(text: &str) -> String {
        BusConfig::parse(text, Some(Path::new("robot.toml")))
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn errors_name_the_file_and_field() {
        let e = err("[robot]\nname = \"a/b\"\n[zenoh]\nlisten=[\"tcp/127.0.0.1:1\"]");
        assert!(e.contains("robot.toml") && e.contains("robot.name"), "{e}");
        let e = err("[robot]\nname = \"r\"\n[zenoh]\nmode = \"client\"");
        assert!(e.contains("zenoh.connect"), "{e}");
        let e = err("[robot]\nname = \"r\"\n[zenoh]\nlisten = [\"nonsense\"]");
        assert!(e.contains("zenoh.listen") && e.contains("nonsense"), "{e}");
        let e = err("[robot]\nname = \"r\"\n[zenoh]\nlisen = []");
        assert!(e.contains("lisen"), "{e}");
        let e = err("[zenoh]\nlisten = []");
        assert!(e.contains("robot"), "{e}");
        let e = err("[robot]\nname = \"r\"\n");
        assert!(e.contains("reach no one"), "{e}");
        let e = err("[robot]\nname = \"r\"\n[zenoh]\nmode = \"router\"");
        assert!(e.contains("router"), "{e}");
    }

    #[test]
    fn a_missing_file_is_named() {
        let e = BusConfig::load(Path::new("/nonexistent/robot.toml")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/robot.toml"), "{e}");
    }

    /// A folder with a fake CA and certificate (PEM blocks, not real keys: parsing checks only).
    fn pem_dir() -> tempfile::TempDir {
        let d = tempfile::tempdir().unwrap();
        let cert = "-----BEGIN CERTIFICATE-----\nAA==\n-----END CERTIFICATE-----\n";
        std::fs::write(d.path().join("ca.pem"), cert).unwrap();
        std::fs::write(d.path().join("me.pem"), cert).unwrap();
        std::fs::write(
            d.path().join("me.key"),
            "-----BEGIN PRIVATE KEY-----\nAA==\n-----END PRIVATE KEY-----\n",
        )
        .unwrap();
        d
    }

    fn parse_in(dir: &Path, text: &str) -> Result<BusConfig, ConfigError> {
        let file = dir.join("robot.toml");
        std::fs::write(&file, text).unwrap();
        BusConfig::load(&file)
    }

    const TLS: &str = "[robot]\nname = \"r\"\n[zenoh]\nlisten = [\"tls/127.0.0.1:7447\"]\n\
                       [zenoh.tls]\nroot_ca_certificate = \"ca.pem\"\n";

    #[test]
    fn tls_maps_to_zenohs_settings_with_paths_from_the_config_folder() {
        let d = pem_dir();
        let text = format!(
            "{TLS}certificate = \"me.pem\"\nprivate_key = \"me.key\"\n\
             [zenoh.access]\nenabled = true\nworker = [\"w\"]\nconsole = [\"c\"]\n"
        );
        let c = parse_in(d.path(), &text).unwrap();
        let tls = c.zenoh.tls.as_ref().unwrap();
        assert!(tls.mtls && tls.verify_name_on_connect, "secure defaults");
        let z = c.to_zenoh().unwrap();
        let get = |k: &str| z.get_json(k).unwrap();
        let ca = d.path().join("ca.pem").display().to_string();
        assert_eq!(
            get("transport/link/tls/root_ca_certificate"),
            format!("{ca:?}")
        );
        let me = d.path().join("me.pem").display().to_string();
        assert_eq!(
            get("transport/link/tls/listen_certificate"),
            format!("{me:?}")
        );
        assert_eq!(
            get("transport/link/tls/connect_certificate"),
            format!("{me:?}")
        );
        assert_eq!(get("transport/link/tls/enable_mtls"), "true");
        assert_eq!(get("access_control/enabled"), "true");
        assert_eq!(get("access_control/default_permission"), "\"deny\"");
        let subjects = get("access_control/subjects");
        assert!(
            subjects.contains("\"w\"") && subjects.contains("\"c\""),
            "{subjects}"
        );
    }

    #[test]
    fn the_running_programs_identity_wins() {
        let d = pem_dir();
        let text = format!(
            "{TLS}[zenoh.tls.identities.someone-else]\ncertificate = \"x.pem\"\n\
             private_key = \"x.key\"\n"
        );
        // This program has no certificate: a TLS listener needs one.
        let e = parse_in(d.path(), &text).unwrap_err().to_string();
        assert!(
            e.contains("zenoh.tls.certificate") && e.contains("listens"),
            "{e}"
        );
        // The entry of another program is not checked, the one of this program is.
        let me = crate::security::program_name();
        let text = format!(
            "{TLS}[zenoh.tls.identities.{me:?}]\ncertificate = \"me.pem\"\n\
             private_key = \"me.key\"\n"
        );
        let c = parse_in(d.path(), &text).unwrap();
        let id = c.zenoh.tls.as_ref().unwrap().identity(&me).unwrap();
        assert_eq!(id.certificate, Path::new("me.pem"));
    }

    #[test]
    fn security_errors_name_the_field() {
        let d = pem_dir();
        let e = |text: &str| parse_in(d.path(), text).unwrap_err().to_string();
        let plain = "[robot]\nname = \"r\"\n[zenoh]\nconnect = [\"tls/127.0.0.1:7447\"]\n";
        assert!(e(plain).contains("`zenoh.tls`"), "{}", e(plain));
        let no_ca = TLS.replace("ca.pem", "missing.pem");
        let m = e(&no_ca);
        assert!(
            m.contains("zenoh.tls.root_ca_certificate") && m.contains("missing.pem"),
            "{m}"
        );
        let key_as_cert = format!("{TLS}certificate = \"me.key\"\nprivate_key = \"me.key\"\n");
        let m = e(&key_as_cert);
        assert!(
            m.contains("zenoh.tls.certificate") && m.contains("CERTIFICATE"),
            "{m}"
        );
        let half = format!("{TLS}certificate = \"me.pem\"\n");
        assert!(e(&half).contains("zenoh.tls.private_key"), "{}", e(&half));
        let typo = format!("{TLS}mtsl = true\n");
        assert!(e(&typo).contains("mtsl"), "{}", e(&typo));
        let ok = format!("{TLS}certificate = \"me.pem\"\nprivate_key = \"me.key\"\n");
        let m = e(&format!(
            "{ok}[zenoh.access]\nenabled = true\nconsole = [\"c\"]\n"
        ));
        assert!(
            m.contains("zenoh.access.worker") && m.contains("nobody"),
            "{m}"
        );
        let m = e(&format!(
            "{}mtls = false\n[zenoh.access]\nenabled = true\nworker = [\"w\"]\nconsole = [\"c\"]\n",
            ok
        ));
        assert!(m.contains("zenoh.access") && m.contains("mtls"), "{m}");
        let m = e(&format!(
            "{ok}[zenoh.access]\nenabled = true\nfile = \"acl.json5\"\nworker = [\"w\"]\n"
        ));
        assert!(
            m.contains("zenoh.access.worker") && m.contains("file"),
            "{m}"
        );
        let m = e(&format!(
            "{ok}[zenoh.access]\nenabled = true\nfile = \"acl.json5\"\n"
        ));
        assert!(
            m.contains("zenoh.access.file") && m.contains("acl.json5"),
            "{m}"
        );
        let m = e(
            "[robot]\nname = \"r\"\n[zenoh]\nlisten = [\"tcp/127.0.0.1:1\"]\n\
             [zenoh.access]\nenabled = true\nworker = [\"w\"]\nconsole = [\"c\"]\n",
        );
        assert!(
            m.contains("zenoh.access") && m.contains("[zenoh.tls]"),
            "{m}"
        );
    }

    #[test]
    fn an_acl_file_is_used_as_it_is() {
        let d = pem_dir();
        std::fs::write(
            d.path().join("acl.json5"),
            "{ enabled: true, default_permission: 'allow', rules: [], subjects: [], policies: [] }",
        )
        .unwrap();
        let text = format!(
            "{TLS}certificate = \"me.pem\"\nprivate_key = \"me.key\"\n\
             [zenoh.access]\nenabled = true\nfile = \"acl.json5\"\n"
        );
        let c = parse_in(d.path(), &text).unwrap();
        let z = c.to_zenoh().unwrap();
        assert_eq!(
            z.get_json("access_control/default_permission").unwrap(),
            "\"allow\""
        );
    }

    #[test]
    fn existing_configs_stay_valid() {
        let text =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/robot.toml"))
                .unwrap();
        let c = BusConfig::parse(&text, None).unwrap();
        assert!(c.zenoh.tls.is_none() && !c.zenoh.access.enabled);
    }
}
