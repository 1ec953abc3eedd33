//! A bounds-checked CDR decoder for `sensor_msgs/msg/LaserScan` (and the
//! matching encoder, for the bag writer and tests). The reader and writer
//! cursors are shared with the `nav_msgs/msg/Odometry` codec (`odom.rs`).
//!
//! Layout (OMG CDR, XCDR1 as rosbag2 writes it): a 4-byte encapsulation header
//! (`00 01` little-endian, `00 00` big-endian, two option bytes), then the
//! payload, whose primitives are aligned to their size counted from the start
//! of the payload (not of the buffer):
//!
//! ```text
//! header.stamp  i32 sec, u32 nanosec
//! header.frame_id  u32 length (including the NUL), bytes
//! f32 angle_min, angle_max, angle_increment, time_increment, scan_time, range_min, range_max
//! u32 n, n × f32 ranges
//! u32 m, m × f32 intensities
//! ```
//!
//! Every length is checked against the bytes that remain before anything is
//! allocated, so a corrupt message claiming 4 GB of ranges costs nothing.

/// A decoded `sensor_msgs/msg/LaserScan`, fields as in the message (SI units,
/// radians, laser frame).
#[derive(Clone, Debug, PartialEq)]
pub struct LaserScanMsg {
    /// `header.stamp.sec`.
    pub sec: i32,
    /// `header.stamp.nanosec`.
    pub nanosec: u32,
    /// `header.frame_id`.
    pub frame_id: String,
    /// Angle of the first beam, radians.
    pub angle_min: f32,
    /// Angle of the last beam, radians.
    pub angle_max: f32,
    /// Angle between beams, radians.
    pub angle_increment: f32,
    /// Time between beams, seconds.
    pub time_increment: f32,
    /// Time between scans, seconds.
    pub scan_time: f32,
    /// Shortest valid range, metres.
    pub range_min: f32,
    /// Longest valid range, metres.
    pub range_max: f32,
    /// Ranges, metres.
    pub ranges: Vec<f32>,
    /// Intensities (device units); often empty.
    pub intensities: Vec<f32>,
}

impl LaserScanMsg {
    /// `header.stamp` in seconds.
    pub fn stamp(&self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }
}

/// Why a CDR payload is not the message it should be (a LaserScan, an Odometry).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CdrError {
    /// Fewer than 4 bytes: no encapsulation header.
    #[error("message is {0} bytes long, shorter than the 4-byte CDR header")]
    NoHeader(usize),
    /// An encapsulation other than plain CDR (e.g. XCDR2 or parameter lists).
    #[error("unsupported CDR encapsulation {0:#04x} {1:#04x} (expected 00 00 or 00 01)")]
    Encapsulation(u8, u8),
    /// The payload ends inside a field.
    #[error("message ends inside `{field}` (needs {need} bytes at offset {offset}, has {have})")]
    Truncated {
        /// Field being read.
        field: &'static str,
        /// Payload offset of the field.
        offset: usize,
        /// Bytes needed.
        need: u64,
        /// Bytes left.
        have: usize,
    },
    /// A string field (a frame id) is not NUL-terminated UTF-8.
    #[error("{0} is not a NUL-terminated UTF-8 string")]
    BadString(&'static str),
}

/// A cursor over a CDR payload; offsets count from the payload start.
pub(super) struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
    little: bool,
}

impl<'a> Reader<'a> {
    /// Checks the 4-byte encapsulation header and starts at the payload.
    pub(super) fn open(data: &'a [u8]) -> Result<Reader<'a>, CdrError> {
        if data.len() < 4 {
            return Err(CdrError::NoHeader(data.len()));
        }
        let little = match (data[0], data[1]) {
            (0, 1) => true,
            (0, 0) => false,
            (a, b) => return Err(CdrError::Encapsulation(a, b)),
        };
        Ok(Reader {
            buf: &data[4..],
            pos: 0,
            little,
        })
    }

    fn take(&mut self, n: u64, field: &'static str) -> Result<&'a [u8], CdrError> {
        let have = self.buf.len() - self.pos;
        if n > have as u64 {
            return Err(CdrError::Truncated {
                field,
                offset: self.pos,
                need: n,
                have,
            });
        }
        let s = &self.buf[self.pos..self.pos + n as usize];
        self.pos += n as usize;
        Ok(s)
    }

    fn align(&mut self, a: usize, field: &'static str) -> Result<(), CdrError> {
        let pad = (a - self.pos % a) % a;
        self.take(pad as u64, field).map(|_| ())
    }

    pub(super) fn u32(&mut self, field: &'static str) -> Result<u32, CdrError> {
        self.align(4, field)?;
        let b: [u8; 4] = self.take(4, field)?.try_into().expect("4 bytes");
        Ok(if self.little {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        })
    }

    fn f32(&mut self, field: &'static str) -> Result<f32, CdrError> {
        self.u32(field).map(f32::from_bits)
    }

    /// A `double`, aligned to 8 from the payload start (XCDR1, as rosbag2 writes).
    pub(super) fn f64(&mut self, field: &'static str) -> Result<f64, CdrError> {
        self.align(8, field)?;
        let b: [u8; 8] = self.take(8, field)?.try_into().expect("8 bytes");
        Ok(f64::from_bits(if self.little {
            u64::from_le_bytes(b)
        } else {
            u64::from_be_bytes(b)
        }))
    }

    /// A `sequence<float>`: the count is checked against the remaining bytes
    /// before the vector is allocated.
    fn f32_seq(&mut self, field: &'static str) -> Result<Vec<f32>, CdrError> {
        let n = self.u32(field)?;
        let bytes = self.take(u64::from(n) * 4, field)?;
        Ok(bytes
            .chunks_exact(4)
            .map(|c| {
                let b: [u8; 4] = c.try_into().expect("4 bytes");
                f32::from_bits(if self.little {
                    u32::from_le_bytes(b)
                } else {
                    u32::from_be_bytes(b)
                })
            })
            .collect())
    }

    pub(super) fn string(&mut self, field: &'static str) -> Result<String, CdrError> {
        let n = self.u32(field)?;
        let bytes = self.take(u64::from(n), field)?;
        // The length counts the terminating NUL; a zero length is tolerated as "".
        let body = match bytes.split_last() {
            None => &[][..],
            Some((0, body)) => body,
            Some(_) => return Err(CdrError::BadString(field)),
        };
        std::str::from_utf8(body)
            .map(str::to_owned)
            .map_err(|_| CdrError::BadString(field))
    }
}

/// Decodes a CDR-serialized LaserScan (with its 4-byte encapsulation header).
/// Trailing bytes after the intensities are ignored (CDR pads to 4 or 8).
pub fn decode_laser_scan(data: &[u8]) -> Result<LaserScanMsg, CdrError> {
    let mut r = Reader::open(data)?;
    let sec = r.u32("header.stamp.sec")? as i32;
    let nanosec = r.u32("header.stamp.nanosec")?;
    let frame_id = r.string("header.frame_id")?;
    Ok(LaserScanMsg {
        sec,
        nanosec,
        frame_id,
        angle_min: r.f32("angle_min")?,
        angle_max: r.f32("angle_max")?,
        angle_increment: r.f32("angle_increment")?,
        time_increment: r.f32("time_increment")?,
        scan_time: r.f32("scan_time")?,
        range_min: r.f32("range_min")?,
        range_max: r.f32("range_max")?,
        ranges: r.f32_seq("ranges")?,
        intensities: r.f32_seq("intensities")?,
    })
}

/// Builds a CDR payload (encapsulation header first); primitives are aligned
/// to their size from the payload start, as [`Reader`] expects.
pub(super) struct Writer {
    out: Vec<u8>,
    little: bool,
}

impl Writer {
    pub(super) fn new(little: bool) -> Writer {
        Writer {
            out: vec![0u8, u8::from(little), 0, 0],
            little,
        }
    }

    fn align(&mut self, a: usize) {
        while !(self.out.len() - 4).is_multiple_of(a) {
            self.out.push(0);
        }
    }

    pub(super) fn u32(&mut self, v: u32) {
        self.align(4);
        let b = if self.little {
            v.to_le_bytes()
        } else {
            v.to_be_bytes()
        };
        self.out.extend_from_slice(&b);
    }

    pub(super) fn f64(&mut self, v: f64) {
        self.align(8);
        let b = if self.little {
            v.to_bits().to_le_bytes()
        } else {
            v.to_bits().to_be_bytes()
        };
        self.out.extend_from_slice(&b);
    }

    pub(super) fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.out.extend_from_slice(s.as_bytes());
        self.out.push(0);
    }

    pub(super) fn finish(self) -> Vec<u8> {
        self.out
    }
}

/// Encodes a LaserScan as CDR (little- or big-endian), header included: the
/// inverse of [`decode_laser_scan`], for writing test bags.
pub fn encode_laser_scan(msg: &LaserScanMsg, little_endian: bool) -> Vec<u8> {
    let mut w = Writer::new(little_endian);
    w.u32(msg.sec as u32);
    w.u32(msg.nanosec);
    w.string(&msg.frame_id);
    for v in [
        msg.angle_min,
        msg.angle_max,
        msg.angle_increment,
        msg.time_increment,
        msg.scan_time,
        msg.range_min,
        msg.range_max,
    ] {
        w.u32(v.to_bits());
    }
    for seq in [&msg.ranges, &msg.intensities] {
        w.u32(seq.len() as u32);
        for v in seq {
            w.u32(v.to_bits());
        }
    }
    w.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(frame: &str) -> LaserScanMsg {
        LaserScanMsg {
            sec: 37595,
            nanosec: 433_000_000,
            frame_id: frame.into(),
            angle_min: -2.356,
            angle_max: 2.356,
            angle_increment: 0.5,
            time_increment: 1e-4,
            scan_time: 1.0 / 15.0,
            range_min: 0.05,
            range_max: 25.0,
            ranges: vec![1.0, 2.5, f32::INFINITY, 0.01],
            intensities: vec![7501.0, 34807.0, 0.0, 9.0],
        }
    }

    #[test]
    fn round_trips_both_endiannesses_and_all_paddings() {
        // Frame ids of length 0..4 exercise every padding before angle_min.
        for frame in ["", "l", "la", "las", "laser"] {
            for little in [true, false] {
                let m = sample(frame);
                let bytes = encode_laser_scan(&m, little);
                assert_eq!(decode_laser_scan(&bytes).unwrap(), m, "{frame} {little}");
            }
        }
    }

    #[test]
    fn known_bytes_little_endian() {
        // Hand-laid bytes: stamp 1 s 2 ns, frame "ab" (len 3 + 1 pad), seven
        // floats, 1 range (1.5), 0 intensities.
        let mut b = vec![
            0, 1, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 3, 0, 0, 0, b'a', b'b', 0, 0,
        ];
        for _ in 0..7 {
            b.extend_from_slice(&0.25f32.to_le_bytes());
        }
        b.extend_from_slice(&1u32.to_le_bytes());
        b.extend_from_slice(&1.5f32.to_le_bytes());
        b.extend_from_slice(&0u32.to_le_bytes());
        let m = decode_laser_scan(&b).unwrap();
        assert_eq!((m.sec, m.nanosec, m.frame_id.as_str()), (1, 2, "ab"));
        assert_eq!(m.ranges, vec![1.5]);
        assert!(m.intensities.is_empty());
        assert_eq!(m.range_max, 0.25);
    }

    #[test]
    fn a_claim_of_4_gb_of_ranges_is_a_truncation_error() {
        let mut m = sample("laser");
        m.ranges.clear();
        m.intensities.clear();
        let mut b = encode_laser_scan(&m, true);
        // The ranges count sits 8 bytes from the end (n, then m = 0).
        let at = b.len() - 8;
        b[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        match decode_laser_scan(&b) {
            Err(CdrError::Truncated { field, need, .. }) => {
                assert_eq!(field, "ranges");
                assert_eq!(need, u64::from(u32::MAX) * 4);
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn every_prefix_is_an_error_never_a_panic() {
        let b = encode_laser_scan(&sample("laser"), false);
        for cut in 0..b.len() {
            assert!(decode_laser_scan(&b[..cut]).is_err(), "cut at {cut}");
        }
    }

    #[test]
    fn bad_encapsulation_and_strings_are_named() {
        let mut b = encode_laser_scan(&sample("x"), true);
        b[1] = 0x07;
        assert_eq!(decode_laser_scan(&b), Err(CdrError::Encapsulation(0, 7)));
        let mut b = encode_laser_scan(&sample("x"), true);
        b[4 + 8 + 4 + 1] = b'!'; // overwrite the NUL
        assert_eq!(
            decode_laser_scan(&b),
            Err(CdrError::BadString("header.frame_id"))
        );
    }
}
