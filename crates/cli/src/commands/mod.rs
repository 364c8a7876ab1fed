pub mod mesh;
pub mod metrics;
pub mod shapes;

/// Prints one JSON object on stdout (the `--json` contract).
pub fn print_json(v: &impl serde::Serialize) -> anyhow::Result<()> {
    println!("{}", serde_json::to_string_pretty(v)?);
    Ok(())
}
