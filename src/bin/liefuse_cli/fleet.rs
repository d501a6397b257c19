//! `liefuse replay A.mcap B.mcap … -o OUTDIR --jobs N`: many logs, each replayed as alone, on `N` threads, with
//! one summary table (printed, and written as CSV with `--table`).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use indicatif::{ProgressBar, ProgressStyle};
use liefuse::replay::{self, ReplayError, ReplayOptions, Summary};

/// One log's row of the table.
struct Row {
    input: PathBuf,
    output: PathBuf,
    result: Result<Summary, ReplayError>,
}

/// The CSV columns, in order (the Python fleet table has the same ones).
const COLUMNS: [&str; 16] = [
    "log",
    "output",
    "status",
    "duration_s",
    "imu_messages",
    "mag_messages",
    "mag_paired",
    "acc_used",
    "mag_used",
    "estimates",
    "skipped",
    "reinitialised",
    "gyro_bias_x_rps",
    "gyro_bias_y_rps",
    "gyro_bias_z_rps",
    "error",
];

impl Row {
    /// `ok`, `damaged` (stopped early, estimates before the damage kept) or `failed` (could not start).
    fn status(&self) -> &'static str {
        match &self.result {
            Ok(s) if s.failure.is_none() => "ok",
            Ok(_) => "damaged",
            Err(_) => "failed",
        }
    }

    fn cells(&self) -> Vec<String> {
        let mut cells = vec![self.input.display().to_string(), self.output.display().to_string(), self.status().into()];
        match &self.result {
            Ok(s) => {
                let duration = s.span_ns.map_or(0.0, |(a, b)| (b - a) as f64 * 1e-9);
                let bias = s.last_estimate.map(|e| e.gyro_bias_rps);
                cells.push(format!("{duration:.3}"));
                let used = |uses: &std::collections::BTreeMap<&str, u64>| uses.get("used").copied().unwrap_or(0);
                for n in [
                    s.imu_messages,
                    s.mag_messages,
                    s.mag_used,
                    used(&s.acc_use),
                    used(&s.mag_use),
                    s.estimates_written,
                    s.skipped_total(),
                ] {
                    cells.push(n.to_string());
                }
                cells.push(s.reinitialised.to_string());
                for k in 0..3 {
                    cells.push(bias.map_or(String::new(), |b| format!("{:e}", b[k])));
                }
                cells.push(s.failure.as_ref().map_or(String::new(), ToString::to_string));
            }
            Err(e) => {
                cells.extend(std::iter::repeat_n(String::new(), COLUMNS.len() - 4));
                cells.push(e.to_string());
            }
        }
        cells
    }
}

/// A CSV field, quoted when it needs to be.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_owned()
    }
}

/// Replays every input into `out_dir` on `jobs` threads; exit code 0 when all logs replayed whole, 1 when one
/// stopped on damage, 2 when one could not start (or the arguments are unusable).
pub fn replay_many(
    inputs: &[PathBuf],
    out_dir: &Path,
    options: &ReplayOptions,
    jobs: usize,
    table: Option<&Path>,
) -> ExitCode {
    let outputs: Vec<PathBuf> = inputs.iter().map(|i| out_dir.join(replay::output_name(i))).collect();
    for (k, o) in outputs.iter().enumerate() {
        if let Some(j) = outputs[..k].iter().position(|p| p == o) {
            eprintln!(
                "error: {} and {} would both be written to {}; rename one",
                inputs[j].display(),
                inputs[k].display(),
                o.display()
            );
            return ExitCode::from(2);
        }
    }
    if let Err(e) = std::fs::create_dir_all(out_dir) {
        eprintln!("error: {}: {e}", out_dir.display());
        return ExitCode::from(2);
    }
    let bar = ProgressBar::new(inputs.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} logs ({per_sec}, {eta} left)")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let next = AtomicUsize::new(0);
    let results: Vec<Mutex<Option<Result<Summary, ReplayError>>>> = inputs.iter().map(|_| Mutex::new(None)).collect();
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, inputs.len().max(1)) {
            scope.spawn(|| loop {
                let k = next.fetch_add(1, Ordering::Relaxed);
                let Some(input) = inputs.get(k) else { break };
                let result = replay::replay(input, &outputs[k], options, |_| {});
                *results[k].lock().unwrap_or_else(std::sync::PoisonError::into_inner) = Some(result);
                bar.inc(1);
            });
        }
    });
    bar.finish_and_clear();
    let rows: Vec<Row> = inputs
        .iter()
        .zip(outputs)
        .zip(results)
        .map(|((input, output), r)| {
            let result = r.into_inner().unwrap_or_else(std::sync::PoisonError::into_inner);
            // Every index below the inputs' count was taken by a thread, so each slot holds a result.
            let result = result.unwrap_or_else(|| Err(ReplayError::NoImuTopic(Vec::new())));
            Row { input: input.clone(), output, result }
        })
        .collect();
    print_table(&rows);
    if let Some(path) = table {
        let mut csv = COLUMNS.join(",") + "\n";
        for row in &rows {
            let cells: Vec<String> = row.cells().iter().map(|c| csv_field(c)).collect();
            let _ = writeln!(csv, "{}", cells.join(","));
        }
        if let Err(e) = std::fs::write(path, csv) {
            eprintln!("error: {}: {e}", path.display());
            return ExitCode::from(2);
        }
        println!("table: {}", path.display());
    }
    let worst = rows
        .iter()
        .map(|r| match r.status() {
            "ok" => 0,
            "damaged" => 1,
            _ => 2,
        })
        .max()
        .unwrap_or(0);
    ExitCode::from(worst)
}

fn print_table(rows: &[Row]) {
    println!(
        "{:<32} {:>8} {:>10} {:>8} {:>10} {:>8} {:>7}  {:<36} error",
        "log", "status", "duration_s", "imu", "estimates", "skipped", "reinit", "final gyro bias, deg/s"
    );
    let (mut ok, mut messages, mut elapsed) = (0, 0, 0.0);
    for row in rows {
        let name =
            row.input.file_name().map_or_else(|| row.input.display().to_string(), |n| n.to_string_lossy().into());
        match &row.result {
            Ok(s) => {
                ok += usize::from(s.failure.is_none());
                messages += s.messages_read;
                elapsed += s.elapsed_s;
                let duration = s.span_ns.map_or(0.0, |(a, b)| (b - a) as f64 * 1e-9);
                let bias = s.last_estimate.map_or("-".to_owned(), |e| {
                    let b = e.gyro_bias_rps.map(f64::to_degrees);
                    format!("{:+.4} {:+.4} {:+.4}", b[0], b[1], b[2])
                });
                let error = s.failure.as_ref().map_or(String::new(), ToString::to_string);
                println!(
                    "{name:<32} {:>8} {duration:>10.3} {:>8} {:>10} {:>8} {:>7}  {bias:<36} {error}",
                    row.status(),
                    s.imu_messages,
                    s.estimates_written,
                    s.skipped_total(),
                    s.reinitialised
                );
            }
            Err(e) => println!(
                "{name:<32} {:>8} {:>10} {:>8} {:>10} {:>8} {:>7}  {:<36} {e}",
                "failed", "-", "-", "-", "-", "-", "-"
            ),
        }
    }
    println!(
        "{ok} of {} logs replayed whole; {messages} messages in {elapsed:.3} s of replay time (summed over threads)",
        rows.len()
    );
}
