use std::io::Write;

use delaylab::scenario;

use crate::cli::{ListFormat, ScenarioCommand};

pub fn run(command: ScenarioCommand, out: &mut impl Write) -> anyhow::Result<()> {
    match command {
        ScenarioCommand::Check { file, format } => {
            let scenario = scenario::load(&file)?;
            match format {
                ListFormat::Table => write!(out, "{}", scenario::format_runs(&scenario))?,
                ListFormat::Json => writeln!(out, "{}", serde_json::to_string_pretty(&scenario)?)?,
            }
            Ok(())
        }
        ScenarioCommand::New { kind } => {
            write!(out, "{}", scenario::template(kind))?;
            Ok(())
        }
    }
}
