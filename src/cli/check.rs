//! The device checks: `selftest` and `devices`.

use super::{DeviceArgs, Report};
use crate::error::{Error, Result};
use crate::selftest;
use clap::Args;

#[derive(Args, Debug)]
pub struct SelftestArgs {
    #[command(flatten)]
    pub device: DeviceArgs,
    /// Only kernels whose name contains this text (e.g. attention, matmul).
    #[arg(long)]
    pub kernel: Option<String>,
    /// Print one JSON object (device, results, passed, failed) instead of a table.
    #[arg(long)]
    pub json: bool,
}

impl SelftestArgs {
    /// Check the kernels; the report fails when any case does.
    ///
    /// # Errors
    /// When the device cannot be opened.
    pub fn run(self) -> Result<Report> {
        // The kernel check prefers any GPU adapter, CPU drivers included.
        let dev = self.device.open_for(true)?;
        let filter = |k: &str| self.kernel.as_deref().is_none_or(|f| k.contains(f));
        let results = selftest::run(&dev, &filter)?;
        let failed = results.iter().filter(|r| !r.ok).count();
        // The set the device runs by default; kernels with variants are
        // checked under every set (their tiled cases are labelled so).
        let kernels = dev.gpu().map(|g| g.kernel_set());
        let device = match kernels {
            Some(k) => format!("{}, {k} kernels by default", dev.name()),
            None => dev.name(),
        };
        let text = if self.json {
            let obj = serde_json::json!({
                "device": dev.name(),
                "kernels": kernels,
                "results": results,
                "passed": results.len() - failed,
                "failed": failed,
            });
            serde_json::to_string_pretty(&obj)
                .map_err(|e| Error::Invalid(format!("selftest --json: {e}")))?
                + "\n"
        } else {
            selftest::table(&device, &results)
        };
        Ok(Report {
            text,
            failed: failed > 0,
            ..Default::default()
        })
    }
}

/// `sta-tfm devices`: one line per adapter.
pub fn devices() -> Report {
    let list = crate::gpu::list_adapters();
    if list.is_empty() {
        return "no GPU adapters found (the CPU backend is always available: --device cpu)\n"
            .to_string()
            .into();
    }
    list.iter()
        .map(|a| format!("{a}\n"))
        .collect::<String>()
        .into()
}
