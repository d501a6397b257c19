//! The bounded CDR reader and the decoders of the messages an image log holds: Image, CompressedImage (PNG,
//! JPEG), CameraInfo, and `/tf_static` with the chain of transforms between two frames.

use nalgebra::{Isometry3, Quaternion as NQuaternion, Translation3, UnitQuaternion};

use crate::camera::PinholeRadTan;
use crate::replay::messages::Time;
use crate::vio::euroc::{decode_gray_png, gray_from_rgb, OwnedGray, MAX_IMAGE_BYTES, MAX_IMAGE_PIXELS};

/// A CDR reader over one message: the encapsulation header, then fields aligned to their size from its end.
pub(super) struct Cdr<'a> {
    data: &'a [u8],
    at: usize,
    little: bool,
}

impl<'a> Cdr<'a> {
    fn new(data: &'a [u8]) -> Result<Self, String> {
        match data {
            [0, kind @ (0 | 1), _, _, ..] => Ok(Self { data, at: 4, little: *kind == 1 }),
            [a, b, _, _, ..] => Err(format!("CDR encapsulation {a:#04x}{b:02x} is not plain CDR (BE or LE)")),
            _ => Err(format!("{} bytes is too short for a CDR message", data.len())),
        }
    }

    fn take(&mut self, n: usize, align: usize) -> Result<&'a [u8], String> {
        let start = 4 + (self.at - 4).next_multiple_of(align);
        let end = start.checked_add(n).filter(|&e| e <= self.data.len()).ok_or_else(|| {
            format!("the message ends at byte {} where {n} more bytes are due at {start}", self.data.len())
        })?;
        self.at = end;
        Ok(&self.data[start..end])
    }

    fn u32(&mut self) -> Result<u32, String> {
        let b: [u8; 4] = self.take(4, 4)?.try_into().map_err(|_| "CDR: u32".to_owned())?;
        Ok(if self.little { u32::from_le_bytes(b) } else { u32::from_be_bytes(b) })
    }

    fn f64(&mut self) -> Result<f64, String> {
        let b: [u8; 8] = self.take(8, 8)?.try_into().map_err(|_| "CDR: f64".to_owned())?;
        Ok(if self.little { f64::from_le_bytes(b) } else { f64::from_be_bytes(b) })
    }

    fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1, 1)?[0])
    }

    /// A sequence of `size`-byte elements: its length, checked against what the message holds.
    fn sequence(&mut self, size: usize) -> Result<usize, String> {
        let n = self.u32()? as usize;
        let room = self.data.len() - self.at;
        if n.saturating_mul(size) > room {
            return Err(format!("a sequence claims {n} elements of {size} bytes, the message has {room} left"));
        }
        Ok(n)
    }

    fn bytes(&mut self) -> Result<&'a [u8], String> {
        let n = self.sequence(1)?;
        self.take(n, 1)
    }

    fn string(&mut self) -> Result<String, String> {
        let raw = self.bytes()?;
        let raw = raw.strip_suffix(&[0]).unwrap_or(raw);
        String::from_utf8(raw.to_vec()).map_err(|_| "a string is not UTF-8".to_owned())
    }

    fn f64s<const N: usize>(&mut self) -> Result<[f64; N], String> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64()?;
        }
        Ok(out)
    }

    /// `std_msgs/msg/Header`: the stamp (`None` when zero or negative) and the frame.
    fn header(&mut self) -> Result<(Option<u64>, String), String> {
        let sec = self.u32()? as i32;
        let nanosec = self.u32()?;
        let stamp = Time { sec, nanosec }.to_ns();
        Ok((stamp, self.string()?))
    }
}

/// A decoded `sensor_msgs/msg/Image` or `CompressedImage`, pixels borrowed.
pub(super) struct ImageMessage<'a> {
    pub(super) stamp_ns: Option<u64>,
    pub(super) frame_id: String,
    /// `(width, height, encoding, big endian, step)` of a raw image; `None` for a compressed one.
    pub(super) raw: Option<(u32, u32, String, bool, u32)>,
    /// The compressed image's format.
    pub(super) format: String,
    pub(super) data: &'a [u8],
}

pub(super) fn decode_image(data: &[u8], compressed: bool) -> Result<ImageMessage<'_>, String> {
    let mut c = Cdr::new(data)?;
    let (stamp_ns, frame_id) = c.header()?;
    if compressed {
        let format = c.string()?;
        return Ok(ImageMessage { stamp_ns, frame_id, raw: None, format, data: c.bytes()? });
    }
    let height = c.u32()?;
    let width = c.u32()?;
    let encoding = c.string()?;
    let big = c.u8()? != 0;
    let step = c.u32()?;
    Ok(ImageMessage {
        stamp_ns,
        frame_id,
        raw: Some((width, height, encoding, big, step)),
        format: String::new(),
        data: c.bytes()?,
    })
}

/// The grey image of a message (module documentation for the encodings).
pub(super) fn image_to_gray(m: &ImageMessage<'_>) -> Result<OwnedGray, String> {
    let Some((width, height, encoding, big, step)) = &m.raw else {
        let format = m.format.to_ascii_lowercase();
        if format.contains("png") {
            return decode_gray_png(std::io::Cursor::new(m.data));
        }
        if format.contains("jpeg") || format.contains("jpg") {
            return decode_gray_jpeg(m.data);
        }
        return Err(format!("compressed format `{}` is not supported (PNG or JPEG)", m.format));
    };
    let (w, h, step) = (*width as usize, *height as usize, *step as usize);
    let channels = match encoding.as_str() {
        "mono8" | "8UC1" => 1,
        "mono16" | "16UC1" => 2,
        "rgb8" | "bgr8" | "8UC3" => 3,
        "rgba8" | "bgra8" | "8UC4" => 4,
        other => {
            return Err(format!(
                "encoding `{other}` is not supported (mono8, mono16, rgb8, bgr8, rgba8, bgra8, 8UC1, 16UC1, 8UC3, 8UC4)"
            ))
        }
    };
    if w == 0 || h == 0 || w.saturating_mul(h).saturating_mul(channels) > MAX_IMAGE_BYTES {
        return Err(format!("{w}×{h} is empty or larger than {MAX_IMAGE_BYTES} bytes"));
    }
    if step < w * channels {
        return Err(format!("step {step} is shorter than a row of {w} {encoding} pixels"));
    }
    let needed = step * (h - 1) + w * channels;
    if m.data.len() < needed {
        return Err(format!("truncated: {} bytes for {h} rows of step {step} ({needed} needed)", m.data.len()));
    }
    let bgr = encoding.starts_with("bgr") || encoding.starts_with("8UC");
    let mut pixels = Vec::with_capacity(w * h);
    for y in 0..h {
        let row = &m.data[y * step..y * step + w * channels];
        match channels {
            1 => pixels.extend_from_slice(row),
            2 => pixels.extend(row.chunks_exact(2).map(|p| if *big { p[0] } else { p[1] })),
            _ if bgr => pixels.extend(row.chunks_exact(channels).map(|p| gray_from_rgb(p[2], p[1], p[0]))),
            _ => pixels.extend(row.chunks_exact(channels).map(|p| gray_from_rgb(p[0], p[1], p[2]))),
        }
    }
    Ok(OwnedGray { width: w, height: h, pixels })
}

/// Decodes a JPEG into its luma channel (a colour JPEG's Y, as libjpeg's grey output is), strictly (a truncated
/// or corrupt stream is an error, not grey fill), at most
/// [`MAX_IMAGE_PIXELS`].
pub(super) fn decode_gray_jpeg(data: &[u8]) -> Result<OwnedGray, String> {
    use zune_core::{bytestream::ZCursor, colorspace::ColorSpace, options::DecoderOptions};
    let side = MAX_IMAGE_PIXELS.isqrt() as usize;
    let options = DecoderOptions::default()
        .jpeg_set_out_colorspace(ColorSpace::Luma)
        .set_max_width(side)
        .set_max_height(side)
        .set_strict_mode(true);
    let mut decoder = zune_jpeg::JpegDecoder::new_with_options(ZCursor::new(data), options);
    let pixels = decoder.decode().map_err(|e| format!("corrupt or truncated JPEG: {e:?}"))?;
    let info = decoder.info().ok_or("a JPEG without its header")?;
    let (width, height) = (usize::from(info.width), usize::from(info.height));
    if pixels.len() != width * height {
        return Err(format!("the JPEG decoded to {} bytes for {width}×{height} grey pixels", pixels.len()));
    }
    Ok(OwnedGray { width, height, pixels })
}

/// What a `CameraInfo` message gives the run.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct CameraInfo {
    pub(super) frame_id: String,
    pub(super) width: u32,
    pub(super) height: u32,
    pub(super) camera: PinholeRadTan<f64>,
}

pub(super) fn decode_camera_info(data: &[u8]) -> Result<CameraInfo, String> {
    let mut c = Cdr::new(data)?;
    let (_, frame_id) = c.header()?;
    let height = c.u32()?;
    let width = c.u32()?;
    let model = c.string()?;
    let n = c.sequence(8)?;
    let mut d = Vec::with_capacity(n);
    for _ in 0..n {
        d.push(c.f64()?);
    }
    let k: [f64; 9] = c.f64s()?;
    if !matches!(model.as_str(), "plumb_bob" | "radtan" | "radial-tangential") {
        return Err(format!("distortion_model `{model}` is not supported (plumb_bob: k1, k2, p1, p2)"));
    }
    if !(4..=5).contains(&d.len()) || d.get(4).is_some_and(|&k3| k3 != 0.0) {
        return Err(format!("d must be [k1, k2, p1, p2] or with k3 = 0, got {d:?}"));
    }
    let (fx, fy, cx, cy) = (k[0], k[4], k[2], k[5]);
    let pixels = u64::from(width) * u64::from(height);
    if !(fx > 0.0 && fy > 0.0) || k.iter().chain(&d).any(|v| !v.is_finite()) || pixels == 0 || pixels > MAX_IMAGE_PIXELS
    {
        return Err(format!(
            "k {k:?} and d {d:?} must be finite with fx, fy > 0, and the size {width}×{height} positive, at most {MAX_IMAGE_PIXELS} pixels"
        ));
    }
    Ok(CameraInfo {
        frame_id,
        width,
        height,
        camera: PinholeRadTan { fx, fy, cx, cy, distortion: [d[0], d[1], d[2], d[3]] },
    })
}

/// The transforms of a `TFMessage`: `(parent, child, parent_from_child)`.
pub(super) fn decode_tf(data: &[u8]) -> Result<Vec<(String, String, Isometry3<f64>)>, String> {
    let mut c = Cdr::new(data)?;
    // Each transform takes at least 8 (stamp) + 4 + 4 (two strings) + 56 (seven f64) bytes.
    let n = c.sequence(72)?;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let (_, parent) = c.header()?;
        let child = c.string()?;
        let [x, y, z]: [f64; 3] = c.f64s()?;
        let [qx, qy, qz, qw]: [f64; 4] = c.f64s()?;
        let q = NQuaternion::new(qw, qx, qy, qz);
        let norm = q.norm();
        let unit = (norm - 1.0).abs() < 1e-3;
        if ![x, y, z].iter().all(|v| v.is_finite()) || !unit {
            return Err(format!("the transform {parent} → {child} is not finite or its quaternion not of unit norm"));
        }
        out.push((
            parent,
            child,
            Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_quaternion(q)),
        ));
    }
    Ok(out)
}

/// The pose of frame `to` in frame `from` (`p_from = T · p_to`) through a tree of `(parent, child, T)` transforms.
pub(super) fn frame_pose(
    tree: &[(String, String, Isometry3<f64>)],
    from: &str,
    to: &str,
) -> Result<Isometry3<f64>, String> {
    // The pose of `frame` in each of its ancestors, nearest first (the frame itself with the identity).
    let chain = |frame: &str| {
        let mut out = vec![(frame.to_owned(), Isometry3::identity())];
        while out.len() <= tree.len() {
            let (last, pose) = out[out.len() - 1].clone();
            let Some((parent, _, t)) = tree.iter().rev().find(|(_, c, _)| *c == last) else { break };
            out.push((parent.clone(), t * pose));
        }
        out
    };
    let (up_from, up_to) = (chain(from), chain(to));
    for (ancestor, root_from_to) in &up_to {
        if let Some((_, root_from_from)) = up_from.iter().find(|(a, _)| a == ancestor) {
            return Ok(root_from_from.inverse() * root_from_to);
        }
    }
    Err(format!("no chain of /tf_static transforms joins `{from}` and `{to}`"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn iso(x: f64, yaw: f64) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::new(x, 0.2, -0.1), UnitQuaternion::from_euler_angles(0.1, -0.2, yaw))
    }

    #[test]
    fn frame_pose_joins_two_branches_of_a_tree() {
        let (base_from_imu, base_from_cam) = (iso(0.1, 0.3), iso(-0.4, 1.2));
        let tree = vec![
            ("base".to_owned(), "imu".to_owned(), base_from_imu),
            ("base".to_owned(), "cam".to_owned(), base_from_cam),
        ];
        let imu_from_cam = frame_pose(&tree, "imu", "cam").unwrap();
        let expected = base_from_imu.inverse() * base_from_cam;
        assert!((imu_from_cam.to_homogeneous() - expected.to_homogeneous()).abs().max() < 1e-12);
        let direct = frame_pose(&tree[1..], "base", "cam").unwrap();
        assert!((direct.to_homogeneous() - base_from_cam.to_homogeneous()).abs().max() < 1e-12);
        assert!(frame_pose(&tree, "imu", "lidar").is_err());
        // A cycle ends the search.
        let cycle =
            vec![("a".to_owned(), "b".to_owned(), iso(0.0, 0.0)), ("b".to_owned(), "a".to_owned(), iso(1.0, 0.0))];
        assert!(frame_pose(&cycle, "a", "c").is_err());
    }

    #[test]
    fn cdr_lengths_past_the_message_are_refused_before_allocation() {
        // An Image whose data claims 4 GiB.
        let mut m = vec![0u8, 1, 0, 0];
        m.extend(1u32.to_le_bytes()); // sec
        m.extend(0u32.to_le_bytes()); // nanosec
        m.extend(1u32.to_le_bytes()); // frame_id ""
        m.extend([0, 0, 0, 0]);
        m.extend(2u32.to_le_bytes()); // height
        m.extend(2u32.to_le_bytes()); // width
        m.extend(6u32.to_le_bytes());
        m.extend(b"mono8\0");
        m.extend([0, 0]); // is_bigendian, padding
        m.extend(2u32.to_le_bytes()); // step
        m.extend(u32::MAX.to_le_bytes());
        let e = decode_image(&m, false).err().unwrap();
        assert!(e.contains("claims 4294967295"), "{e}");
        assert!(Cdr::new(&[0, 2, 0, 0]).is_err());
        assert!(decode_tf(&[0, 1, 0, 0, 255, 255, 255, 0]).is_err());
    }
}
