//! The soak folder's files: `soak.csv`, `quality.csv`, `faults.csv`, `agent/launcher.txt`,
//! `kernel_sets.csv` (the final map: id, size, target sensation as sensed), `summary.txt`,
//! `soak.json`, and the figures `memory.png` and `quality.png` (faults as dashed lines).

use std::path::Path;

use super::checks::SoakSummary;
use super::monitor::{Monitor, PROCESSES};
use crate::process::AgentError;
use crate::report::{self, figures, num, Csv};

impl Monitor<'_> {
    pub(super) fn write_files(&self, summary: &SoakSummary) -> Result<(), AgentError> {
        let out = &self.options.out;
        let mut header = vec![
            "t_s".to_string(),
            "samples".into(),
            "samples_ingested".into(),
            "kernel_sets".into(),
            "members".into(),
        ];
        for p in PROCESSES {
            header.push(format!("{p}_rss_mib"));
            header.push(format!("{p}_cpu_percent"));
        }
        let mut csv = Csv::new(&header);
        for r in &self.rows {
            let mut cells = vec![
                num(r.t_s),
                r.samples.to_string(),
                r.ingested.to_string(),
                r.kernel_sets.to_string(),
                r.members.to_string(),
            ];
            for c in r.costs {
                cells.push(c.map_or(String::new(), |c| num(c.rss_mib)));
                cells.push(c.map_or(String::new(), |c| num(c.cpu_percent)));
            }
            csv.row(&cells);
        }
        csv.write(&out.join("soak.csv"))?;
        let mut q =
            Csv::new(&["t_s", "samples", "kernel_sets", "members", "trustworthiness", "continuity"].map(String::from));
        for r in &self.quality {
            q.row(&[
                num(r.t_s),
                r.point.samples.to_string(),
                r.point.kernel_sets.to_string(),
                r.point.members.to_string(),
                num(r.point.trustworthiness),
                num(r.point.continuity),
            ]);
        }
        q.write(&out.join("quality.csv"))?;
        let mut text = String::from("t_s,fault,back_s,detail\n");
        for f in &self.faults {
            text += &format!(
                "{},{},{},\"{}\"\n",
                num(f.t_s),
                f.fault,
                f.back_s.map_or(String::new(), num),
                f.detail.replace('"', "'")
            );
        }
        report::write_atomic(&out.join("faults.csv"), text.as_bytes())?;
        report::write_atomic(&out.join("agent/launcher.txt"), (self.launcher_log.join("\n") + "\n").as_bytes())?;
        if let Some(map) = &self.final_map {
            let mut header = vec!["id".to_string(), "size".into()];
            header.extend(report::numbered("s", map.fields));
            let mut k = Csv::new(&header);
            for i in 0..map.len() {
                let mut cells = vec![i.to_string(), map.set_size(i).to_string()];
                // The target sensation as the body gave it (the map holds it as perceived).
                let mut target = map.target(i).to_vec();
                crate::map::unperceive(&mut target, self.config.map.sensation_exponent);
                cells.extend(target.iter().map(|v| num(*v as f64)));
                k.row(&cells);
            }
            k.write(&out.join("kernel_sets.csv"))?;
        }
        report::write_atomic(&out.join("summary.txt"), summary.table.as_bytes())?;
        report::write_json(&out.join("soak.json"), &summary.json)?;
        self.figures(out)?;
        Ok(())
    }

    fn figures(&self, out: &Path) -> Result<(), AgentError> {
        let markers: Vec<f64> = self.faults.iter().map(|f| f.t_s / 60.0).collect();
        let minutes: Vec<f64> = self.rows.iter().map(|r| r.t_s / 60.0).collect();
        let memory: Vec<(&str, Vec<f64>)> = PROCESSES
            .iter()
            .enumerate()
            .map(|(k, name)| (*name, self.rows.iter().map(|r| r.costs[k].map_or(f64::NAN, |c| c.rss_mib)).collect()))
            .collect();
        let title = format!("{}: resident memory, faults marked", self.config.name);
        figures::timeline(&out.join("memory.png"), &title, "resident memory (MiB)", &minutes, &memory, &markers, false)
            .map_err(|e| AgentError::Figure(e.to_string()))?;
        let qm: Vec<f64> = self.quality.iter().map(|q| q.t_s / 60.0).collect();
        let quality = vec![
            ("trustworthiness", self.quality.iter().map(|q| q.point.trustworthiness).collect::<Vec<_>>()),
            ("continuity", self.quality.iter().map(|q| q.point.continuity).collect()),
        ];
        let title = format!("{}: the map against the body (MDS, k = 10), faults marked", self.config.name);
        figures::timeline(&out.join("quality.png"), &title, "quality", &qm, &quality, &markers, true)
            .map_err(|e| AgentError::Figure(e.to_string()))?;
        Ok(())
    }
}
