//! Service names: `<prefix>/plan`, `<prefix>/state`, `<prefix>/status`,
//! `<prefix>/command`.

/// The four service names. [`ServiceNames::default`] gives
/// `excavator/plan`, `excavator/state`, `excavator/status`,
/// `excavator/command`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    /// Plan service.
    pub plan: String,
    /// State service.
    pub state: String,
    /// Status service.
    pub status: String,
    /// Operator command service (the one the onboard process subscribes to).
    pub command: String,
}

impl ServiceNames {
    /// `<prefix>/plan`, `<prefix>/state`, `<prefix>/status`, `<prefix>/command`.
    pub fn with_prefix(prefix: &str) -> Self {
        let p = prefix.trim_end_matches('/');
        Self {
            plan: format!("{p}/plan"),
            state: format!("{p}/state"),
            status: format!("{p}/status"),
            command: format!("{p}/command"),
        }
    }
}

impl Default for ServiceNames {
    fn default() -> Self {
        Self::with_prefix(super::DEFAULT_PREFIX)
    }
}
