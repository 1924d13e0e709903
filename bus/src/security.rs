//! TLS, mutual TLS and access control of the robot's zenoh session: the `[zenoh.tls]` and
//! `[zenoh.access]` sections of `robot.toml`, checked, and mapped onto zenoh's
//! `transport/link/tls/*` and `access_control` settings. docs/security.md has the threat model
//! and the tested set-up step by step.
//!
//! ```toml
//! [zenoh]
//! listen = ["tls/0.0.0.0:7447"]
//! [zenoh.tls]
//! root_ca_certificate = "certs/ca.pem"   # the robot's own CA (paths relative to this file)
//! certificate = "certs/vca-rt.pem"       # this process's certificate chain (PEM)...
//! private_key = "certs/vca-rt.key"       # ...and its key (PEM, PKCS#8)
//! mtls = true                            # peers must show a certificate of the CA (default)
//! verify_name_on_connect = true          # the listener's certificate must name its host
//! # One file for several processes: the certificate of the running program by its name.
//! [zenoh.tls.identities.vca-console]
//! certificate = "certs/vca-console.pem"
//! private_key = "certs/vca-console.key"
//!
//! [zenoh.access]                         # needs mtls: rules keyed by certificate common name
//! enabled = true
//! worker = ["vca-worker"]                # may publish ActionChunk and WorkerHealth
//! console = ["vca-console"]              # may publish Prompt and OperatorCommand
//! controller = ["vca-rt"]                # may publish Proprio, Action, JointState, RtStatus
//! open_keys = []                         # more keys anyone may publish on (key expressions)
//! # or, instead of the lists: a zenoh `access_control` object in JSON5, used as it is
//! # file = "acl.json5"
//! ```
//!
//! The generated access control denies by default. Anyone may declare subscribers, queryables
//! and liveliness tokens on any key, and publish camera frames, masks and the link diagnostics;
//! only the named common names may publish on the keys of their role, and nobody may publish on a
//! key not listed (a wildcard put such as `vca/robot/*` included, which would otherwise reach the
//! chunk subscriber). Rules apply on ingress, in every process that reads the section: a sample
//! refused there never reaches that process's subscribers.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use serde_json::json;
use vca_protocol::Keys;

/// A certificate chain and its private key, both PEM files.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Identity {
    /// Certificate chain (PEM), this process's certificate first.
    pub certificate: PathBuf,
    /// Its private key (PEM).
    pub private_key: PathBuf,
}

/// The `[zenoh.tls]` section: how this process proves who it is and whom it trusts on `tls/`
/// endpoints. Paths are relative to the config file's folder.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsSection {
    /// The certificate authority every peer's certificate must chain to (PEM). Required: a
    /// robot trusts its own CA, never the system's web CAs.
    pub root_ca_certificate: PathBuf,
    /// This process's certificate chain (PEM), shown when listening and, with `mtls`, when
    /// connecting. Required when listening on TLS or with `mtls`, unless `identities` has one
    /// for this program.
    #[serde(default)]
    pub certificate: Option<PathBuf>,
    /// The private key of `certificate` (PEM).
    #[serde(default)]
    pub private_key: Option<PathBuf>,
    /// Mutual TLS: a listener accepts only peers showing a certificate of the CA (and every
    /// process shows its own). On by default; access control needs it.
    #[serde(default = "yes")]
    pub mtls: bool,
    /// A connecting process checks that the listener's certificate names the host it connected
    /// to (a `subjectAltName` DNS name or IP address). On by default.
    #[serde(default = "yes")]
    pub verify_name_on_connect: bool,
    /// Per-program certificates, by program name (`vca-rt`, `vca-ml`, `vca-console`,
    /// `vca-recorder`, `vca-sim-scene`...): when one file is shared by the processes of a
    /// machine, each takes its own. Wins over `certificate` / `private_key`.
    #[serde(default)]
    pub identities: BTreeMap<String, Identity>,
}

fn yes() -> bool {
    true
}

/// The `[zenoh.access]` section: who may publish on the keys that move the robot.
#[derive(Debug, Clone, Default, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AccessSection {
    /// Enforce the rules (off: the section is ignored).
    #[serde(default)]
    pub enabled: bool,
    /// Certificate common names that may publish ActionChunk and WorkerHealth (the ml-worker,
    /// or vca-sim-scene in simulation).
    #[serde(default)]
    pub worker: Vec<String>,
    /// Certificate common names that may publish Prompt and OperatorCommand (the console).
    #[serde(default)]
    pub console: Vec<String>,
    /// Certificate common names that may publish Proprio, Action, JointState and RtStatus
    /// (rt-core). Empty: anyone may (they move nothing; the worker's chunks made from them are
    /// still checked by rt-core's limits).
    #[serde(default)]
    pub controller: Vec<String>,
    /// More key expressions anyone may publish on.
    #[serde(default)]
    pub open_keys: Vec<String>,
    /// A zenoh `access_control` object (JSON5) used as it is, instead of the generated rules
    /// (then `worker`, `console`, `controller` and `open_keys` must be empty).
    #[serde(default)]
    pub file: Option<PathBuf>,
}

/// Every kind of message zenoh's access control knows.
const ALL_MESSAGES: [&str; 9] = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
];

/// Keys of one role and the common names allowed to publish on them.
fn roles<'a>(
    keys: &Keys,
    access: &'a AccessSection,
) -> Vec<(&'static str, Vec<String>, &'a [String])> {
    vec![
        (
            "worker",
            vec![keys.chunk(), keys.worker_health()],
            &access.worker[..],
        ),
        (
            "console",
            vec![keys.prompt(), keys.command()],
            &access.console[..],
        ),
        (
            "controller",
            vec![keys.proprio(), keys.action(), keys.joints(), keys.status()],
            &access.controller[..],
        ),
    ]
}

impl AccessSection {
    /// Checks the section; `Err((field, message))`.
    pub(crate) fn check(&self, tls: Option<&TlsSection>) -> Result<(), (&'static str, String)> {
        if !self.enabled {
            return Ok(());
        }
        match tls {
            None => {
                return Err((
                    "zenoh.access",
                    "access control by certificate common name needs [zenoh.tls]".into(),
                ));
            }
            Some(t) if !t.mtls => {
                return Err((
                    "zenoh.access",
                    "access control needs zenoh.tls.mtls = true (without it a listener does not \
                     know who connected)"
                        .into(),
                ));
            }
            Some(_) => {}
        }
        let lists = [
            ("zenoh.access.worker", &self.worker),
            ("zenoh.access.console", &self.console),
            ("zenoh.access.controller", &self.controller),
        ];
        if self.file.is_some() {
            let mut given = lists.iter().filter(|(_, l)| !l.is_empty()).map(|(f, _)| *f);
            let field = given
                .next()
                .or((!self.open_keys.is_empty()).then_some("zenoh.access.open_keys"));
            if let Some(field) = field {
                return Err((
                    field,
                    "zenoh.access.file replaces the generated rules: leave the lists empty".into(),
                ));
            }
            return Ok(());
        }
        for (field, list) in &lists[..2] {
            if list.is_empty() {
                return Err((
                    field,
                    "empty: nobody could publish these (name the certificate common names)".into(),
                ));
            }
        }
        for (field, list) in lists {
            if let Some(n) = list.iter().find(|n| n.trim().is_empty()) {
                return Err((field, format!("{n:?} is not a certificate common name")));
            }
        }
        for k in &self.open_keys {
            if let Err(e) = zenoh::key_expr::OwnedKeyExpr::autocanonize(k.clone()) {
                return Err((
                    "zenoh.access.open_keys",
                    format!("{k:?} is not a key expression: {e}"),
                ));
            }
        }
        Ok(())
    }

    /// The zenoh `access_control` object (JSON) of the generated rules for the robot of `keys`.
    pub fn generated_rules(&self, keys: &Keys) -> serde_json::Value {
        let mut open: Vec<String> = vec![
            format!("vca/{}/camera/*", keys.robot()),
            keys.masks(),
            keys.diag_ping(),
            keys.diag_pong(),
        ];
        open.extend(self.open_keys.iter().cloned());
        let mut rules = vec![
            json!({
                "id": "declare_anything",
                "messages": ALL_MESSAGES.iter().filter(|m| **m != "put" && **m != "delete")
                    .collect::<Vec<_>>(),
                "flows": ["ingress", "egress"],
                "permission": "allow",
                "key_exprs": ["**"],
            }),
            json!({
                "id": "publish_anything",
                "messages": ["put", "delete"],
                "flows": ["egress"],
                "permission": "allow",
                "key_exprs": ["**"],
            }),
        ];
        let mut subjects = vec![json!({ "id": "anyone" })];
        let mut anyone_rules = vec!["declare_anything", "publish_anything", "publish_open"];
        let mut policies = Vec::new();
        for (role, role_keys, names) in roles(keys, self) {
            if names.is_empty() {
                open.extend(role_keys);
                continue;
            }
            let rule = format!("publish_{role}");
            rules.push(json!({
                "id": rule,
                "messages": ["put", "delete"],
                "flows": ["ingress"],
                "permission": "allow",
                "key_exprs": role_keys,
            }));
            subjects.push(json!({ "id": role, "cert_common_names": names }));
            policies.push(
                json!({ "id": format!("{role}_policy"), "rules": [rule], "subjects": [role] }),
            );
        }
        rules.push(json!({
            "id": "publish_open",
            "messages": ["put", "delete"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": open,
        }));
        anyone_rules.sort_unstable();
        policies.insert(
            0,
            json!({ "id": "anyone_policy", "rules": anyone_rules, "subjects": ["anyone"] }),
        );
        json!({
            "enabled": true,
            "default_permission": "deny",
            "rules": rules,
            "subjects": subjects,
            "policies": policies,
        })
    }
}

impl TlsSection {
    /// The certificate and key this program shows: its entry in `identities`, else
    /// `certificate` / `private_key`; `None` when there are none.
    pub fn identity(&self, program: &str) -> Option<Identity> {
        if let Some(id) = self.identities.get(program) {
            return Some(id.clone());
        }
        match (&self.certificate, &self.private_key) {
            (Some(c), Some(k)) => Some(Identity {
                certificate: c.clone(),
                private_key: k.clone(),
            }),
            _ => None,
        }
    }

    /// Checks the section for a process with these endpoints; `Err((field, message))`.
    pub(crate) fn check(
        &self,
        program: &str,
        listens_tls: bool,
        base: &Path,
    ) -> Result<(), (&'static str, String)> {
        if self.certificate.is_some() != self.private_key.is_some() {
            let field = if self.certificate.is_some() {
                "zenoh.tls.private_key"
            } else {
                "zenoh.tls.certificate"
            };
            return Err((field, "certificate and private_key go together".into()));
        }
        pem_file(
            "zenoh.tls.root_ca_certificate",
            &resolve(base, &self.root_ca_certificate),
            "CERTIFICATE",
        )?;
        match self.identity(program) {
            Some(id) => {
                let field = if self.identities.contains_key(program) {
                    (
                        "zenoh.tls.identities.certificate",
                        "zenoh.tls.identities.private_key",
                    )
                } else {
                    ("zenoh.tls.certificate", "zenoh.tls.private_key")
                };
                pem_file(field.0, &resolve(base, &id.certificate), "CERTIFICATE")?;
                pem_file(field.1, &resolve(base, &id.private_key), "PRIVATE KEY")?;
            }
            None if listens_tls || self.mtls => {
                return Err((
                    "zenoh.tls.certificate",
                    format!(
                        "`{program}` {} but has no certificate (zenoh.tls.certificate and \
                         private_key, or zenoh.tls.identities.{program})",
                        if listens_tls {
                            "listens on a tls/ endpoint"
                        } else {
                            "must show one (mtls)"
                        }
                    ),
                ));
            }
            None => {}
        }
        Ok(())
    }

    /// The zenoh settings (path, JSON5 value) for `program`; paths resolved against `base`.
    pub(crate) fn zenoh_settings(&self, program: &str, base: &Path) -> Vec<(&'static str, String)> {
        let path = |p: &Path| json!(resolve(base, p).display().to_string()).to_string();
        let mut s = vec![
            (
                "transport/link/tls/root_ca_certificate",
                path(&self.root_ca_certificate),
            ),
            ("transport/link/tls/enable_mtls", self.mtls.to_string()),
            (
                "transport/link/tls/verify_name_on_connect",
                self.verify_name_on_connect.to_string(),
            ),
        ];
        if let Some(id) = self.identity(program) {
            s.push((
                "transport/link/tls/listen_certificate",
                path(&id.certificate),
            ));
            s.push((
                "transport/link/tls/listen_private_key",
                path(&id.private_key),
            ));
            s.push((
                "transport/link/tls/connect_certificate",
                path(&id.certificate),
            ));
            s.push((
                "transport/link/tls/connect_private_key",
                path(&id.private_key),
            ));
        }
        s
    }
}

/// `p` relative to `base` unless absolute.
fn resolve(base: &Path, p: &Path) -> PathBuf {
    if p.is_absolute() {
        p.to_owned()
    } else {
        base.join(p)
    }
}

/// Checks that `path` is a readable PEM file with a block whose label ends in `label`.
fn pem_file(field: &'static str, path: &Path, label: &str) -> Result<(), (&'static str, String)> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| (field, format!("cannot read {}: {e}", path.display())))?;
    let found = text.lines().any(|l| {
        l.strip_prefix("-----BEGIN ")
            .and_then(|r| r.strip_suffix("-----"))
            .is_some_and(|l| l.ends_with(label))
    });
    if found {
        Ok(())
    } else {
        Err((
            field,
            format!("{} has no PEM `{label}` block", path.display()),
        ))
    }
}

/// The running program's name (its executable's file name without extension), which picks its
/// entry in [`TlsSection::identities`].
pub fn program_name() -> String {
    std::env::args_os()
        .next()
        .and_then(|a| {
            Path::new(&a)
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
        })
        .unwrap_or_default()
}
