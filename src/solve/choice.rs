//! Which solver runs, and where: the settings a job names.

/// Which solver runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    Direct,
    Spike,
    Pcg,
    /// Sequential warm-started per-frame LM, no temporal terms.
    Perframe,
    /// Dense Cholesky of the whole system (tests and tiny problems).
    Dense,
}

impl Backend {
    /// Backends that also run on a GPU.
    pub fn runs_on_gpu(self) -> bool {
        matches!(self, Backend::Direct | Backend::Spike | Backend::Pcg | Backend::Perframe)
    }
}

impl std::str::FromStr for Backend {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s {
            "direct" => Backend::Direct,
            "spike" => Backend::Spike,
            "pcg" => Backend::Pcg,
            "perframe" => Backend::Perframe,
            "dense" => Backend::Dense,
            _ => {
                return Err(format!("unknown backend '{s}' (direct, spike, pcg, perframe, dense)"));
            }
        })
    }
}

impl std::fmt::Display for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let name = match self {
            Backend::Direct => "direct",
            Backend::Spike => "spike",
            Backend::Pcg => "pcg",
            Backend::Perframe => "perframe",
            Backend::Dense => "dense",
        };
        f.write_str(name)
    }
}

/// Arithmetic of the band and its factors on the GPU.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    #[default]
    F64,
    /// A measurement option: on the sample the first factorization is then not positive definite.
    F32,
}

/// Where a solve runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DeviceChoice {
    Cpu,
    Gpu,
    /// The GPU when one can be opened, else the CPU.
    Auto,
}
