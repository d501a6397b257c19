//! MCAP log replay (feature `mcap`): a thin `std` adapter that streams IMU and magnetometer messages from an MCAP
//! file through the attitude filter and writes the estimates to an MCAP file that ROS 2 tools and Foxglove open.
//!
//! Input channels: `sensor_msgs/msg/Imu` and `sensor_msgs/msg/MagneticField`, CDR-encoded with `ros2msg` schemas
//! (ROS 2 bags) or JSON-encoded with the same field names. Topics are found by schema name unless given. Each IMU
//! message is one filter step; its time is the header stamp (the log time when the stamp is zero, and the summary
//! says which was used). Messages are put in stamp order within a reorder window (default 50 ms, a magnetometer
//! message before an IMU message of the same stamp), so a field written after its IMU message at the same stamp
//! still pairs with it; the latest magnetometer message within 0.1 s is paired with the next IMU sample, once.
//!
//! Output channels (CDR, `ros2msg`): `geometry_msgs/msg/PoseStamped` on `/liefuse/pose` (orientation body-to-ENU,
//! position zero) and `geometry_msgs/msg/Vector3Stamped` on `/liefuse/gyro_bias` (rad/s), one message each per IMU
//! sample once the filter is initialised, with the input's stamps.
//!
//! **Damage.** By default the replay skips what it cannot use, counts it per cause in [`Summary::skipped`] and goes
//! on: undecodable messages, duplicate stamps, stamps out of order beyond the window, readings the filter refuses
//! (non-finite, beyond the plausible range, zero vectors; an unusable magnetometer sample is dropped and the IMU
//! sample kept). A gap longer than `max_dt_s` or a clock that jumps backwards is taken as a new epoch once
//! [`JUMP_CONFIRM`] IMU messages in a row agree with it: the filter is initialised again there (counted in
//! [`Summary::reinitialised`]); a single wild stamp is skipped. [`ReplayOptions::strict`] stops at the first such
//! message instead. A truncated or corrupt file always stops the reading (the MCAP framing cannot be resynchronised).
//! The output file is finished properly in every case and holds every estimate produced before the damage.
//!
//! **Memory** is bounded whatever the file claims: no record larger than [`ReplayOptions::max_record_bytes`] is
//! read or decompressed (a larger one is an error), a CDR string longer than its message is refused before any
//! allocation, JSON nests at most 128 levels (serde_json's limit), and the reorder window holds at most
//! [`MAX_REORDER_EVENTS`] messages. The resident memory of a replay is then below about 3 × `max_record_bytes` plus
//! 10 MB.

pub(crate) mod attachments;
mod error;
pub mod messages;
mod output;
pub mod plot;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, Write};
use std::path::Path;
use std::time::Instant;

use nalgebra::Vector3 as NVector3;

use crate::attitude::{AttitudeConfig, AttitudeError, AttitudeFilter, Input, VectorUse};
use crate::imu::ImuSample;
use error::open_error;
pub use error::{load_config, ConfigFileError, ReplayError};
use messages::{Encoding, Imu, MagneticField};
use output::Output;
pub use output::{Discard, Estimate};

/// Schema names recognised as IMU messages.
const IMU_SCHEMAS: [&str; 2] = ["sensor_msgs/msg/Imu", "sensor_msgs/Imu"];
/// Schema names recognised as magnetometer messages.
const MAG_SCHEMAS: [&str; 2] = ["sensor_msgs/msg/MagneticField", "sensor_msgs/MagneticField"];
/// The largest distance in time between a magnetometer message and the IMU message it is paired with.
const MAG_PAIRING_NS: u64 = 100_000_000;
/// Topic of the orientation estimates.
pub const POSE_TOPIC: &str = "/liefuse/pose";
/// Topic of the gyro-bias estimates.
pub const BIAS_TOPIC: &str = "/liefuse/gyro_bias";
/// IMU messages in a row that must agree with a new epoch (after a gap or a backward clock jump) before the
/// filter is initialised there.
pub const JUMP_CONFIRM: u32 = 5;
/// The most messages the reorder window holds; beyond it the oldest is released whatever its stamp.
pub const MAX_REORDER_EVENTS: usize = 4096;
/// How many skipped messages the summary describes one by one (all are counted).
const SKIP_EXAMPLES: usize = 5;

/// What to replay and how.
#[derive(Clone, Debug)]
pub struct ReplayOptions {
    /// The IMU topic; `None` finds it by schema.
    pub imu_topic: Option<String>,
    /// The magnetometer topic; `None` finds it by schema.
    pub mag_topic: Option<String>,
    /// Use the magnetometer (9D); `false` runs the 6D filter.
    pub use_mag: bool,
    /// The filter's configuration.
    pub config: AttitudeConfig<f64>,
    /// Draw orientation and gyro bias over time into this PNG file (also after damage, up to it).
    pub plot: Option<std::path::PathBuf>,
    /// Stop at the first message that cannot be used, in file order (no reordering), instead of skipping it.
    pub strict: bool,
    /// Messages are released in stamp order once a message this much newer has arrived, ns. Default 50 ms.
    pub reorder_window_ns: u64,
    /// The largest MCAP record accepted (also inside a compressed chunk), bytes: the bound on memory. Default
    /// 64 MiB.
    pub max_record_bytes: usize,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        Self {
            imu_topic: None,
            mag_topic: None,
            use_mag: true,
            config: AttitudeConfig::default(),
            plot: None,
            strict: false,
            reorder_window_ns: 50_000_000,
            max_record_bytes: 64 << 20,
        }
    }
}

/// What a replay did.
#[derive(Debug, Default)]
pub struct Summary {
    /// Messages read, on all channels.
    pub messages_read: u64,
    /// IMU messages read.
    pub imu_messages: u64,
    /// Magnetometer messages read.
    pub mag_messages: u64,
    /// Magnetometer messages paired with an IMU sample.
    pub mag_used: u64,
    /// Estimates written (each a pose and a bias message).
    pub estimates_written: u64,
    /// The IMU topic used.
    pub imu_topic: Option<String>,
    /// The magnetometer topic used.
    pub mag_topic: Option<String>,
    /// IMU samples timed by their header stamp.
    pub header_stamps: u64,
    /// IMU samples timed by the log time (zero header stamp).
    pub log_times: u64,
    /// First and last IMU time, ns.
    pub span_ns: Option<(u64, u64)>,
    /// How the filter's updates used the accelerometer, by kind.
    pub acc_use: BTreeMap<&'static str, u64>,
    /// How they used the magnetometer, by kind.
    pub mag_use: BTreeMap<&'static str, u64>,
    /// Messages skipped (default mode), by cause.
    pub skipped: BTreeMap<&'static str, u64>,
    /// The first few skipped messages, each with its error.
    pub skip_examples: Vec<ReplayError>,
    /// Times the filter was initialised again at a new epoch (a gap or a clock jump).
    pub reinitialised: u64,
    /// Orientation resets the filter made itself after inconsistent innovations.
    pub filter_resets: u64,
    /// Samples with a clipped gyro axis.
    pub gyro_clipped: u64,
    /// The last estimate written.
    pub last_estimate: Option<Estimate>,
    /// Wall time of the replay, s.
    pub elapsed_s: f64,
    /// Why the replay stopped early, if it did (the output holds every estimate before it).
    pub failure: Option<ReplayError>,
    /// Why the plot could not be drawn, if one was asked for and failed.
    pub plot_error: Option<String>,
}

impl Summary {
    /// Messages processed per second of wall time.
    pub fn rate_per_s(&self) -> f64 {
        self.messages_read as f64 / self.elapsed_s.max(1e-9)
    }

    /// Counts a skipped message under `cause` and keeps the first few errors.
    fn skip(&mut self, cause: &'static str, error: ReplayError) {
        *self.skipped.entry(cause).or_default() += 1;
        if self.skip_examples.len() < SKIP_EXAMPLES {
            self.skip_examples.push(error);
        }
    }

    /// All messages skipped.
    pub fn skipped_total(&self) -> u64 {
        self.skipped.values().sum()
    }
}

fn vector_use_name(u: VectorUse) -> &'static str {
    match u {
        VectorUse::Used => "used",
        VectorUse::Absent => "absent",
        VectorUse::RejectedNorm => "rejected: norm or dip gate",
        VectorUse::RejectedParallel => "rejected: parallel to gravity",
        VectorUse::RejectedInnovation => "rejected: innovation gate",
        VectorUse::NotUsable => "not usable (accelerometer rejected)",
        VectorUse::Pending => "gathered for the next update",
        VectorUse::RejectedFault => "rejected: stuck or saturated",
        VectorUse::RejectedUnexplained => "rejected: not explained by the hard-iron model",
    }
}

/// Why a filter error makes the replay skip a sample (the summary's cause).
fn filter_cause(error: &AttitudeError) -> &'static str {
    match error {
        AttitudeError::NonFinite(Input::Gyroscope) => "gyroscope reading not finite",
        AttitudeError::NonFinite(_) => "accelerometer reading not finite",
        AttitudeError::OutOfRange(Input::Gyroscope) => "gyroscope reading beyond max_gyro_rps",
        AttitudeError::OutOfRange(_) => "accelerometer reading beyond max_acc_mps2",
        AttitudeError::ZeroNorm(_) => "accelerometer reading zero",
        AttitudeError::NonPositiveTimeStep { .. } => "IMU stamp out of order",
        AttitudeError::TimeStepTooLarge { .. } => "IMU stamp after a gap (waiting for the new epoch)",
        _ => "numerical failure of the filter",
    }
}

/// A decoded message waiting in the reorder window.
#[derive(Clone, Copy)]
enum Event {
    Mag { t_ns: u64, field: NVector3<f64> },
    Imu { index: u64, stamp_ns: u64, log_ns: u64, gyr: NVector3<f64>, acc: NVector3<f64> },
}

impl Event {
    /// The window's order: stamp, then a magnetometer message before an IMU message, then arrival.
    fn key(&self, arrival: u64) -> (u64, u8, u64) {
        match self {
            Self::Mag { t_ns, .. } => (*t_ns, 0, arrival),
            Self::Imu { stamp_ns, .. } => (*stamp_ns, 1, arrival),
        }
    }
}

/// A run of IMU stamps that disagree with the filter's clock: the start of a new epoch once long enough.
#[derive(Clone, Copy, Default)]
struct EpochCandidate {
    last_ns: u64,
    count: u32,
}

/// What a channel is to the replay.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Role {
    Imu(Encoding),
    Mag(Encoding),
    Other,
}

fn role_of(channel: &mcap::Channel, options: &ReplayOptions) -> Result<Role, ReplayError> {
    let schema = channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default();
    let encoding = Encoding::of(&channel.message_encoding);
    let unsupported = || ReplayError::UnsupportedSchema {
        topic: channel.topic.clone(),
        schema: schema.clone(),
        encoding: channel.message_encoding.clone(),
    };
    let is_imu = IMU_SCHEMAS.contains(&schema.as_str());
    let is_mag = MAG_SCHEMAS.contains(&schema.as_str());
    let wanted_imu = options.imu_topic.as_deref().map_or(is_imu, |t| t == channel.topic);
    let wanted_mag = options.use_mag && options.mag_topic.as_deref().map_or(is_mag, |t| t == channel.topic);
    if wanted_imu {
        return match (is_imu, encoding) {
            (true, Some(e)) => Ok(Role::Imu(e)),
            _ => Err(unsupported()),
        };
    }
    if wanted_mag {
        return match (is_mag, encoding) {
            (true, Some(e)) => Ok(Role::Mag(e)),
            _ => Err(unsupported()),
        };
    }
    Ok(Role::Other)
}

/// Decodes message `index` of `topic`.
fn decode<T: for<'de> serde::Deserialize<'de>>(
    encoding: Encoding,
    data: &[u8],
    topic: &str,
    index: u64,
) -> Result<T, ReplayError> {
    encoding.decode(data).map_err(|error| ReplayError::Decode { topic: topic.to_owned(), index, error })
}

/// The reader of an input file, with the record-length bound of `options`, without its attachments
/// ([`attachments`]).
pub(crate) fn message_reader<R: Read>(
    source: R,
    max_record_bytes: usize,
) -> mcap::io::MessageReader<attachments::WithoutAttachments<R>> {
    let options = mcap::sans_io::LinearReaderOptions::default().with_record_length_limit(max_record_bytes);
    mcap::io::MessageReader::new_with_options(attachments::WithoutAttachments::new(source), options)
}

/// The replay's working state: the filter, the output, the reorder window and the counts.
struct Replayer<'a, W: Write + Seek> {
    options: &'a ReplayOptions,
    filter: AttitudeFilter<f64>,
    out: Output<W>,
    summary: Summary,
    window: BTreeMap<(u64, u8, u64), Event>,
    arrivals: u64,
    latest_mag: Option<(u64, NVector3<f64>)>,
    previous_ns: Option<u64>,
    candidate: Option<EpochCandidate>,
    series: plot::Series,
    on_estimate: &'a mut dyn FnMut(&Estimate),
}

impl<W: Write + Seek> Replayer<'_, W> {
    /// Puts a decoded message in the window and processes what it releases (in strict mode, processes it now).
    fn push(&mut self, event: Event) -> Result<(), ReplayError> {
        if self.options.strict {
            return self.process(event);
        }
        let now = event.key(0).0;
        self.arrivals += 1;
        self.window.insert(event.key(self.arrivals), event);
        let window_ns = self.options.reorder_window_ns;
        loop {
            let full = self.window.len() > MAX_REORDER_EVENTS;
            let Some(entry) = self.window.first_entry() else { break };
            if !(full || entry.key().0.saturating_add(window_ns) < now) {
                break;
            }
            let event = entry.remove();
            self.process(event)?;
        }
        Ok(())
    }

    /// Processes everything left in the window (end of input).
    fn flush(&mut self) -> Result<(), ReplayError> {
        while let Some((_, event)) = self.window.pop_first() {
            self.process(event)?;
        }
        Ok(())
    }

    /// Skips a message in default mode, or stops with `error` in strict mode.
    fn refuse(&mut self, cause: &'static str, error: ReplayError) -> Result<(), ReplayError> {
        if self.options.strict {
            return Err(error);
        }
        self.summary.skip(cause, error);
        Ok(())
    }

    /// Whether a stamp that disagrees with the filter's clock continues a run long enough to be a new epoch.
    fn new_epoch(&mut self, stamp_ns: u64) -> bool {
        let c = match self.candidate {
            Some(c) if stamp_ns > c.last_ns => EpochCandidate { last_ns: stamp_ns, count: c.count + 1 },
            _ => EpochCandidate { last_ns: stamp_ns, count: 1 },
        };
        self.candidate = Some(c);
        c.count >= JUMP_CONFIRM
    }

    fn process(&mut self, event: Event) -> Result<(), ReplayError> {
        let (index, stamp_ns, log_ns, gyr, acc) = match event {
            Event::Mag { t_ns, field } => {
                self.latest_mag = Some((t_ns, field));
                return Ok(());
            }
            Event::Imu { index, stamp_ns, log_ns, gyr, acc } => (index, stamp_ns, log_ns, gyr, acc),
        };
        let Ok(t_ns) = i64::try_from(stamp_ns) else {
            return self.refuse("IMU stamp beyond the i64 clock", ReplayError::StampOutOfRange { index, stamp_ns });
        };
        if let Some(p) = self.previous_ns {
            if stamp_ns <= p {
                let error = ReplayError::TimeNotIncreasing { index, previous_ns: p, stamp_ns };
                if stamp_ns == p || self.options.strict || !self.new_epoch(stamp_ns) {
                    let cause = if stamp_ns == p { "duplicate IMU stamp" } else { "IMU stamp out of order" };
                    return self.refuse(cause, error);
                }
                self.reinitialise();
            }
        }
        let mag = self.latest_mag.take().and_then(|(t, m)| (t.abs_diff(stamp_ns) <= MAG_PAIRING_NS).then_some(m));
        let sample = ImuSample { t_ns, gyr_body_rps: gyr, acc_body_mps2: acc };
        let mut result = self.filter.step(&sample, mag.as_ref());
        let mut mag_used = mag.is_some();
        if let (
            Err(AttitudeError::NonFinite(Input::Magnetometer) | AttitudeError::ZeroNorm(Input::Magnetometer)),
            false,
        ) = (&result, self.options.strict)
        {
            let error =
                ReplayError::Filter { index, error: *result.as_ref().err().unwrap_or(&AttitudeError::Numerical) };
            self.summary.skip("magnetometer sample unusable (zero or not finite), IMU sample kept", error);
            result = self.filter.step(&sample, None);
            mag_used = false;
        }
        if let (Err(AttitudeError::TimeStepTooLarge { .. }), false) = (&result, self.options.strict) {
            if self.new_epoch(stamp_ns) {
                self.reinitialise();
                result = self.filter.step(&sample, mag.as_ref());
            }
        }
        let report = match result {
            Ok(r) => r,
            Err(error) => return self.refuse(filter_cause(&error), ReplayError::Filter { index, error }),
        };
        self.candidate = None;
        self.summary.mag_used += u64::from(mag_used);
        self.previous_ns = Some(stamp_ns);
        let first_ns = self.summary.span_ns.map_or(stamp_ns, |s| s.0);
        self.summary.span_ns = Some((first_ns, stamp_ns));
        *self.summary.acc_use.entry(vector_use_name(report.acc)).or_default() += 1;
        if self.options.use_mag {
            *self.summary.mag_use.entry(vector_use_name(report.mag)).or_default() += 1;
        }
        self.summary.filter_resets += u64::from(report.reset);
        self.summary.gyro_clipped += u64::from(report.gyro_clipped_axes != 0);
        if let Some(state) = self.filter.state() {
            let b = state.gyro_bias_rps;
            let estimate = Estimate {
                stamp_ns,
                log_ns,
                world_from_body_wxyz: state.world_from_body_wxyz(),
                gyro_bias_rps: [b.x, b.y, b.z],
                acc: report.acc,
                mag: report.mag,
                epoch: self.summary.reinitialised,
            };
            self.out.write(&estimate)?;
            (self.on_estimate)(&estimate);
            self.summary.last_estimate = Some(estimate);
            self.summary.estimates_written += 1;
            if self.options.plot.is_some() {
                let (roll, pitch, yaw) = state.current_world_from_body().euler_angles();
                let t = (stamp_ns - first_ns) as f64 * 1e-9;
                self.series.push([
                    t,
                    roll.to_degrees(),
                    pitch.to_degrees(),
                    yaw.to_degrees(),
                    b.x.to_degrees(),
                    b.y.to_degrees(),
                    b.z.to_degrees(),
                ]);
            }
        }
        Ok(())
    }

    /// Starts the filter again at a new epoch.
    fn reinitialise(&mut self) {
        self.filter.reset();
        self.previous_ns = None;
        self.candidate = None;
        self.latest_mag = None;
        self.summary.reinitialised += 1;
    }
}

/// Replays `input` through the filter into `output`. `progress` is called with the number of messages read from
/// time to time. Returns an error only when the replay cannot start (the files); damage met on the way is skipped
/// and counted ([`Summary::skipped`]), or, in strict mode or for a damaged file, in [`Summary::failure`].
pub fn replay(
    input: &Path,
    output: &Path,
    options: &ReplayOptions,
    progress: impl FnMut(u64),
) -> Result<Summary, ReplayError> {
    let file = File::open(input).map_err(open_error(input))?;
    let sink = BufWriter::new(File::create(output).map_err(open_error(output))?);
    let (summary, mut sink) = replay_stream(BufReader::new(file), sink, options, progress)?;
    sink.flush().map_err(|source| ReplayError::Open { path: output.to_owned(), source })?;
    Ok(summary)
}

/// [`replay`] from any byte stream into any seekable sink (a file, memory, or [`Discard`]), which it returns
/// finished.
pub fn replay_stream<R: Read, W: Write + Seek>(
    input: R,
    output: W,
    options: &ReplayOptions,
    progress: impl FnMut(u64),
) -> Result<(Summary, W), ReplayError> {
    replay_stream_with(input, output, options, progress, |_| {})
}

/// [`replay_stream`] that also hands each estimate to `on_estimate` as it is written (the Python binding collects
/// them into arrays this way, the same estimates as the output file's).
pub fn replay_stream_with<R: Read, W: Write + Seek>(
    input: R,
    output: W,
    options: &ReplayOptions,
    mut progress: impl FnMut(u64),
    mut on_estimate: impl FnMut(&Estimate),
) -> Result<(Summary, W), ReplayError> {
    let started = Instant::now();
    let out = Output::create(output)?;
    let filter = AttitudeFilter::new(options.config).map_err(ReplayError::Config)?;
    let mut r = Replayer {
        options,
        filter,
        out,
        summary: Summary::default(),
        window: BTreeMap::new(),
        arrivals: 0,
        latest_mag: None,
        previous_ns: None,
        candidate: None,
        series: plot::Series::new(4000),
        on_estimate: &mut on_estimate,
    };
    let mut roles: BTreeMap<u16, Role> = BTreeMap::new();
    let mut topics_seen: Vec<String> = Vec::new();
    let failure = (|| -> Result<(), ReplayError> {
        for message in message_reader(input, options.max_record_bytes) {
            let message = message.map_err(|source| ReplayError::Mcap { messages: r.summary.messages_read, source })?;
            r.summary.messages_read += 1;
            if r.summary.messages_read.is_multiple_of(4096) {
                progress(r.summary.messages_read);
            }
            let channel = &message.channel;
            let role = match roles.get(&channel.id) {
                Some(role) => *role,
                None => {
                    topics_seen.push(channel.topic.clone());
                    let role = role_of(channel, options)?;
                    let summary = &mut r.summary;
                    match role {
                        Role::Imu(_) if summary.imu_topic.is_none() => summary.imu_topic = Some(channel.topic.clone()),
                        Role::Mag(_) if summary.mag_topic.is_none() => summary.mag_topic = Some(channel.topic.clone()),
                        _ => {}
                    }
                    // A second channel of the same kind found by schema is left alone.
                    let role = match role {
                        Role::Imu(_) if summary.imu_topic.as_deref() != Some(channel.topic.as_str()) => Role::Other,
                        Role::Mag(_) if summary.mag_topic.as_deref() != Some(channel.topic.as_str()) => Role::Other,
                        role => role,
                    };
                    roles.insert(channel.id, role);
                    role
                }
            };
            match role {
                Role::Other => {}
                Role::Mag(encoding) => {
                    let index = r.summary.mag_messages;
                    r.summary.mag_messages += 1;
                    match decode::<MagneticField>(encoding, &message.data, &channel.topic, index) {
                        Ok(m) => {
                            let t_ns = m.header.stamp.to_ns().unwrap_or(message.log_time);
                            let f = m.magnetic_field;
                            r.push(Event::Mag { t_ns, field: NVector3::new(f.x, f.y, f.z) })?;
                        }
                        Err(error) => r.refuse("undecodable magnetometer message", error)?,
                    }
                }
                Role::Imu(encoding) => {
                    let index = r.summary.imu_messages;
                    r.summary.imu_messages += 1;
                    let imu: Imu = match decode(encoding, &message.data, &channel.topic, index) {
                        Ok(imu) => imu,
                        Err(error) => {
                            r.refuse("undecodable IMU message", error)?;
                            continue;
                        }
                    };
                    let stamp_ns = match imu.header.stamp.to_ns() {
                        Some(t) => {
                            r.summary.header_stamps += 1;
                            t
                        }
                        None => {
                            r.summary.log_times += 1;
                            message.log_time
                        }
                    };
                    let (g, a) = (imu.angular_velocity, imu.linear_acceleration);
                    r.push(Event::Imu {
                        index,
                        stamp_ns,
                        log_ns: message.log_time,
                        gyr: NVector3::new(g.x, g.y, g.z),
                        acc: NVector3::new(a.x, a.y, a.z),
                    })?;
                }
            }
        }
        Ok(())
    })()
    .err();
    // What the window holds is processed also after damage: it was read before it.
    let failure = match (failure, r.flush()) {
        (Some(e), _) | (None, Err(e)) => Some(e),
        (None, Ok(())) => None,
    };
    let failure = failure.or_else(|| {
        let summary = &r.summary;
        if let Some(t) = &options.imu_topic {
            if summary.imu_topic.is_none() {
                return Some(ReplayError::TopicNotFound(t.clone()));
            }
        }
        if summary.imu_topic.is_none() {
            return Some(ReplayError::NoImuTopic(topics_seen.clone()));
        }
        match (&options.mag_topic, options.use_mag) {
            (Some(t), true) if summary.mag_topic.is_none() => Some(ReplayError::TopicNotFound(t.clone())),
            _ => None,
        }
    });
    let Replayer { out, mut summary, series, .. } = r;
    progress(summary.messages_read);
    let sink = out.finish()?;
    if let Some(path) = &options.plot {
        summary.plot_error = plot::draw(&series, path).err();
    }
    summary.failure = failure;
    summary.elapsed_s = started.elapsed().as_secs_f64();
    Ok((summary, sink))
}

/// The name of a log's output when several logs are replayed into one folder: the input's file stem and
/// `.liefuse.mcap` (`run_07.mcap` → `run_07.liefuse.mcap`), so that an output never replaces its input.
pub fn output_name(input: &Path) -> std::path::PathBuf {
    let stem = input.file_stem().map_or_else(|| "log".into(), |s| s.to_string_lossy().into_owned());
    format!("{stem}.liefuse.mcap").into()
}

/// One channel of a file, as `info` reports it.
#[derive(Clone, Debug)]
pub struct ChannelInfo {
    /// Topic.
    pub topic: String,
    /// Schema name (empty without a schema).
    pub schema: String,
    /// Message encoding.
    pub encoding: String,
    /// Messages on it.
    pub messages: u64,
    /// First and last log time, ns.
    pub span_ns: (u64, u64),
}

/// What is in an MCAP file: its channels, and the error that stopped the reading if the file is damaged.
pub fn info(input: &Path) -> Result<(Vec<ChannelInfo>, Option<ReplayError>), ReplayError> {
    let file = File::open(input).map_err(open_error(input))?;
    let mut channels: BTreeMap<u16, ChannelInfo> = BTreeMap::new();
    for (read, message) in message_reader(BufReader::new(file), ReplayOptions::default().max_record_bytes).enumerate() {
        let message = match message {
            Ok(m) => m,
            Err(e) => {
                let error = ReplayError::Mcap { messages: read as u64, source: e };
                return Ok((channels.into_values().collect(), Some(error)));
            }
        };
        let c = &message.channel;
        let entry = channels.entry(c.id).or_insert_with(|| ChannelInfo {
            topic: c.topic.clone(),
            schema: c.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default(),
            encoding: c.message_encoding.clone(),
            messages: 0,
            span_ns: (message.log_time, message.log_time),
        });
        entry.messages += 1;
        entry.span_ns.0 = entry.span_ns.0.min(message.log_time);
        entry.span_ns.1 = entry.span_ns.1.max(message.log_time);
    }
    Ok((channels.into_values().collect(), None))
}

/// Whether a channel is one the replay would use by schema, and as what.
pub fn detected_role(channel: &ChannelInfo) -> Option<&'static str> {
    let readable = Encoding::of(&channel.encoding).is_some();
    if readable && IMU_SCHEMAS.contains(&channel.schema.as_str()) {
        Some("IMU")
    } else if readable && MAG_SCHEMAS.contains(&channel.schema.as_str()) {
        Some("magnetometer")
    } else {
        None
    }
}
