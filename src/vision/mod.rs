//! The visual front end (beyond the theses' estimators; Shelley 2014 §5.4 tracks FAST corners): image pyramids,
//! FAST-9 detection bucketed on a grid, pyramidal inverse-compositional Lucas–Kanade tracking with gain
//! compensation and a forward–backward check, gyro-aided two-point RANSAC, and the [`Tracker`] that puts them
//! together. `no_std`: it works on borrowed grayscale views with a stride and in buffers sized once; no allocation.
//! Pixels follow OpenCV: the centre of the top-left pixel is `(0, 0)`, x right, y down.

pub mod fast;
pub mod image;
pub mod klt;
mod klt_fixed;
pub mod ransac;
pub mod tracker;

pub use image::{pyramid_bytes, GrayImage, Level, Pyramid};
pub use tracker::{Track, TrackReport, Tracker, TrackerConfig};

/// Why the front end refused an input.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum VisionError {
    /// The pixels do not hold `height` rows of `width` at `stride` (or a dimension is zero).
    ImageLayout {
        /// Width, pixels.
        width: usize,
        /// Height, pixels.
        height: usize,
        /// Row stride, bytes.
        stride: usize,
        /// Bytes given.
        bytes: usize,
    },
    /// The image is not of the size the tracker was made for.
    ImageSize {
        /// The configured (width, height).
        expected: (usize, usize),
        /// The image's.
        got: (usize, usize),
    },
    /// A pyramid level would be smaller than 8×8 pixels, or there are 0 or more than 8 levels.
    PyramidLevels {
        /// Width, pixels.
        width: usize,
        /// Height, pixels.
        height: usize,
        /// Levels asked for.
        levels: usize,
    },
    /// A pyramid buffer is too small.
    BufferTooSmall {
        /// Bytes needed.
        needed: usize,
        /// Bytes given.
        given: usize,
    },
    /// An image not after the previous one.
    TimeNotIncreasing {
        /// The previous image's time, ns.
        previous_ns: i64,
        /// This image's, ns.
        t_ns: i64,
    },
    /// An invalid configuration.
    Config(crate::ConfigError),
}

impl core::fmt::Display for VisionError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::ImageLayout { width, height, stride, bytes } => write!(
                f,
                "an image of {width}×{height} pixels with a stride of {stride} bytes does not fit {bytes} bytes"
            ),
            Self::ImageSize { expected, got } => {
                write!(f, "the image is {}×{} pixels, the tracker takes {}×{}", got.0, got.1, expected.0, expected.1)
            }
            Self::PyramidLevels { width, height, levels } => {
                write!(f, "{levels} pyramid levels of a {width}×{height} image: 1 to 8, the smallest at least 8×8")
            }
            Self::BufferTooSmall { needed, given } => write!(f, "a pyramid buffer of {given} bytes, {needed} needed"),
            Self::TimeNotIncreasing { previous_ns, t_ns } => {
                write!(f, "an image at {t_ns} ns does not follow the previous one at {previous_ns} ns")
            }
            Self::Config(e) => write!(f, "{e}"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for VisionError {}
