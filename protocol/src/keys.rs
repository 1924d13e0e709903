//! Key expressions of every topic, under `vca/{robot}/`.

use std::fmt;

/// A robot or camera name that cannot be part of a key expression.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{what} {name:?} is not a valid name: use 1-64 of A-Z a-z 0-9 _ -")]
pub struct InvalidName {
    /// What the name names (`robot name`, `camera name`).
    pub what: &'static str,
    /// The rejected name.
    pub name: String,
}

fn check_name(what: &'static str, name: &str) -> Result<(), InvalidName> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok {
        Ok(())
    } else {
        Err(InvalidName {
            what,
            name: name.to_owned(),
        })
    }
}

/// The topics of one robot. Construct with [`Keys::new`]; every method returns a complete key
/// expression.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    robot: String,
}

impl Keys {
    /// Keys for the robot named `robot` (1-64 of `A-Z a-z 0-9 _ -`).
    pub fn new(robot: &str) -> Result<Keys, InvalidName> {
        check_name("robot name", robot)?;
        Ok(Keys {
            robot: robot.to_owned(),
        })
    }

    /// The robot's name.
    pub fn robot(&self) -> &str {
        &self.robot
    }

    /// `vca/{robot}/camera/{name}`: Image or CompressedImage.
    pub fn camera(&self, name: &str) -> Result<String, InvalidName> {
        check_name("camera name", name)?;
        Ok(format!("vca/{}/camera/{name}", self.robot))
    }

    /// `vca/{robot}/camera/*`: every camera.
    pub fn all_cameras(&self) -> String {
        format!("vca/{}/camera/*", self.robot)
    }

    /// `vca/{robot}/proprio`: Proprio, at the policy rate.
    pub fn proprio(&self) -> String {
        self.topic("proprio")
    }

    /// `vca/{robot}/action`: the commanded Action, at the policy rate.
    pub fn action(&self) -> String {
        self.topic("action")
    }

    /// `vca/{robot}/joints`: JointState, at the servo rate decimated.
    pub fn joints(&self) -> String {
        self.topic("joints")
    }

    /// `vca/{robot}/prompt`: Prompt.
    pub fn prompt(&self) -> String {
        self.topic("prompt")
    }

    /// `vca/{robot}/masks`: Masks.
    pub fn masks(&self) -> String {
        self.topic("masks")
    }

    /// `vca/{robot}/chunk`: ActionChunk.
    pub fn chunk(&self) -> String {
        self.topic("chunk")
    }

    /// `vca/{robot}/status`: RtStatus.
    pub fn status(&self) -> String {
        self.topic("status")
    }

    /// `vca/{robot}/command`: OperatorCommand.
    pub fn command(&self) -> String {
        self.topic("command")
    }

    /// `vca/{robot}/worker/health`: WorkerHealth.
    pub fn worker_health(&self) -> String {
        self.topic("worker/health")
    }

    /// `vca/{robot}/diag/ping`: link diagnostics (`vca-ping`), requests.
    pub fn diag_ping(&self) -> String {
        self.topic("diag/ping")
    }

    /// `vca/{robot}/diag/pong`: link diagnostics (`vca-ping`), replies.
    pub fn diag_pong(&self) -> String {
        self.topic("diag/pong")
    }

    /// `vca/{robot}/**`: everything of this robot (recorders).
    pub fn everything(&self) -> String {
        self.topic("**")
    }

    fn topic(&self, suffix: &str) -> String {
        format!("vca/{}/{suffix}", self.robot)
    }
}

impl fmt::Display for Keys {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "vca/{}", self.robot)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_topic_of_the_design() {
        let k = Keys::new("bimanual_ur5").unwrap();
        assert_eq!(k.camera("head").unwrap(), "vca/bimanual_ur5/camera/head");
        assert_eq!(k.proprio(), "vca/bimanual_ur5/proprio");
        assert_eq!(k.action(), "vca/bimanual_ur5/action");
        assert_eq!(k.joints(), "vca/bimanual_ur5/joints");
        assert_eq!(k.prompt(), "vca/bimanual_ur5/prompt");
        assert_eq!(k.masks(), "vca/bimanual_ur5/masks");
        assert_eq!(k.chunk(), "vca/bimanual_ur5/chunk");
        assert_eq!(k.status(), "vca/bimanual_ur5/status");
        assert_eq!(k.command(), "vca/bimanual_ur5/command");
        assert_eq!(k.worker_health(), "vca/bimanual_ur5/worker/health");
        assert_eq!(k.everything(), "vca/bimanual_ur5/**");
    }

    #[test]
    fn names_that_would_break_key_expressions_are_refused() {
        for bad in ["", "a/b", "*", "**", "x$y", "a b", "é", &"x".repeat(65)] {
            assert!(Keys::new(bad).is_err(), "{bad:?}");
        }
        let k = Keys::new("r").unwrap();
        assert!(k.camera("head/../x").is_err());
        assert_eq!(
            k.camera("").unwrap_err().to_string(),
            "camera name \"\" is not a valid name: use 1-64 of A-Z a-z 0-9 _ -"
        );
    }
}
