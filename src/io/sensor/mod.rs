//! 1 kHz path (the DBC is parsed at start-up). The sensor board's sample frame (not CANopen): encoder counts,
//! spring and joint potentiometer ADCs and a sample counter, laid out as `config/sensor_board.dbc` describes.
//! The DBC is parsed once at start-up into a [`SensorLayout`] (bit offsets, lengths, signedness); decoding
//! and encoding then allocate nothing.

use crate::io::can::CanFrame;

/// Message and signal names the layout is read from.
pub const DBC_MESSAGE: &str = "SensorSample";
const SIG_ENCODER: &str = "EncoderCounts";
const SIG_SPRING: &str = "SpringPotAdc";
const SIG_JOINT: &str = "JointPotAdc";
const SIG_COUNTER: &str = "SampleCounter";

/// The shipped DBC, for tools and tests that have no config directory.
pub const SHIPPED_DBC: &str = include_str!("../../../config/sensor_board.dbc");

/// Where one little-endian (Intel) signal sits in the 64-bit payload.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SignalSpec {
    pub start_bit: u8,
    pub bits: u8,
    pub signed: bool,
}

impl SignalSpec {
    fn mask(self) -> u64 {
        if self.bits >= 64 {
            u64::MAX
        } else {
            (1u64 << self.bits) - 1
        }
    }

    /// The signal's raw value (sign-extended when signed). A spec that does not fit in 64 bits reads 0.
    pub fn extract(self, payload: u64) -> i64 {
        let v = payload.checked_shr(u32::from(self.start_bit)).unwrap_or(0) & self.mask();
        let negative =
            self.signed && self.bits > 0 && self.bits < 64 && (v >> (self.bits - 1)) & 1 == 1;
        if negative {
            (v | !self.mask()) as i64
        } else {
            v as i64
        }
    }

    /// Writes `value` (truncated to the signal's width) into `payload`; a spec outside 64 bits writes nothing.
    pub fn insert(self, payload: &mut u64, value: i64) {
        let shift = u32::from(self.start_bit);
        let (Some(field), Some(bits)) = (
            self.mask().checked_shl(shift),
            (value as u64 & self.mask()).checked_shl(shift),
        ) else {
            return;
        };
        *payload = (*payload & !field) | bits;
    }

    /// Largest raw value of an unsigned signal.
    pub fn max_unsigned(self) -> u64 {
        self.mask()
    }
}

/// The precomputed extraction table for the sample frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SensorLayout {
    /// The id the DBC gives (the daemon's config may override it).
    pub dbc_id: u32,
    pub dlc: u8,
    pub encoder: SignalSpec,
    pub spring: SignalSpec,
    pub joint: SignalSpec,
    pub counter: SignalSpec,
}

/// Why a DBC could not become a layout.
#[derive(Debug, thiserror::Error)]
pub enum LayoutError {
    #[error("sensor board DBC does not parse: {0}")]
    Parse(String),
    #[error("sensor board DBC has no message named {DBC_MESSAGE}")]
    NoMessage,
    #[error("sensor board DBC message {DBC_MESSAGE} has no signal {0}")]
    NoSignal(&'static str),
    #[error("signal {0} is big-endian (Motorola); the sensor board is little-endian")]
    BigEndian(&'static str),
    #[error(
        "signal {name} ({start}+{bits} bits) does not fit in a {dlc}-byte frame or is too wide"
    )]
    DoesNotFit {
        name: &'static str,
        start: u64,
        bits: u64,
        dlc: u64,
    },
    #[error("signal {0} must be unsigned")]
    MustBeUnsigned(&'static str),
    #[error("message {DBC_MESSAGE} has {0} bytes; a classic CAN frame has at most 8")]
    TooLong(u64),
}

impl SensorLayout {
    /// Parses a DBC text (at start-up; allocates).
    pub fn from_dbc(text: &str) -> Result<Self, LayoutError> {
        let dbc = can_dbc::Dbc::try_from(text).map_err(|e| LayoutError::Parse(e.to_string()))?;
        let msg = dbc
            .messages
            .iter()
            .find(|m| m.name == DBC_MESSAGE)
            .ok_or(LayoutError::NoMessage)?;
        if msg.size > 8 {
            return Err(LayoutError::TooLong(msg.size));
        }
        let spec = |name: &'static str, max_bits: u64| -> Result<SignalSpec, LayoutError> {
            let s = msg
                .signals
                .iter()
                .find(|s| s.name == name)
                .ok_or(LayoutError::NoSignal(name))?;
            if s.byte_order != can_dbc::ByteOrder::LittleEndian {
                return Err(LayoutError::BigEndian(name));
            }
            // Saturating: the start bit is whatever the file says (a huge one must not overflow).
            if s.size == 0 || s.size > max_bits || s.start_bit.saturating_add(s.size) > msg.size * 8
            {
                return Err(LayoutError::DoesNotFit {
                    name,
                    start: s.start_bit,
                    bits: s.size,
                    dlc: msg.size,
                });
            }
            Ok(SignalSpec {
                start_bit: s.start_bit as u8,
                bits: s.size as u8,
                signed: s.value_type == can_dbc::ValueType::Signed,
            })
        };
        let layout = Self {
            dbc_id: msg.id.raw() & 0x1FFF_FFFF,
            dlc: msg.size as u8,
            encoder: spec(SIG_ENCODER, 32)?,
            spring: spec(SIG_SPRING, 16)?,
            joint: spec(SIG_JOINT, 16)?,
            counter: spec(SIG_COUNTER, 8)?,
        };
        for (name, s) in [
            (SIG_SPRING, layout.spring),
            (SIG_JOINT, layout.joint),
            (SIG_COUNTER, layout.counter),
        ] {
            if s.signed {
                return Err(LayoutError::MustBeUnsigned(name));
            }
        }
        Ok(layout)
    }

    fn payload(data: &[u8]) -> u64 {
        let mut b = [0u8; 8];
        let n = data.len().min(8);
        b[..n].copy_from_slice(&data[..n]);
        u64::from_le_bytes(b)
    }

    /// Raw fields of a frame of this layout's length; `None` if the length differs.
    pub fn decode_raw(&self, data: &[u8]) -> Option<RawSample> {
        if data.len() != usize::from(self.dlc) {
            return None;
        }
        let p = Self::payload(data);
        Some(RawSample {
            encoder_counts: self.encoder.extract(p) as i32,
            spring_adc: self.spring.extract(p) as u16,
            joint_adc: self.joint.extract(p) as u16,
            counter: self.counter.extract(p) as u8,
        })
    }

    /// The frame for `raw` at `id` (standard id). Values wider than their signal are truncated.
    pub fn encode(&self, id: u32, raw: &RawSample) -> CanFrame {
        let mut p = 0u64;
        self.encoder.insert(&mut p, i64::from(raw.encoder_counts));
        self.spring.insert(&mut p, i64::from(raw.spring_adc));
        self.joint.insert(&mut p, i64::from(raw.joint_adc));
        self.counter.insert(&mut p, i64::from(raw.counter));
        let bytes = p.to_le_bytes();
        CanFrame::std_from_parts(id, &bytes[..usize::from(self.dlc.min(8))])
    }

    /// The counter's modulus (256 for 8 bits).
    pub fn counter_modulus(&self) -> u16 {
        1u16 << self.counter.bits.clamp(1, 8)
    }
}

/// One sample as the board sends it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct RawSample {
    pub encoder_counts: i32,
    pub spring_adc: u16,
    pub joint_adc: u16,
    pub counter: u8,
}

/// `physical = raw · scale + offset`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Linear {
    pub scale: f64,
    pub offset: f64,
}

impl Linear {
    pub fn apply(&self, raw: f64) -> f64 {
        raw * self.scale + self.offset
    }

    pub fn invert(&self, physical: f64) -> f64 {
        (physical - self.offset) / self.scale
    }

    fn valid(&self) -> bool {
        self.scale.is_finite() && self.scale != 0.0 && self.offset.is_finite()
    }
}

/// Scaling and plausibility limits, from the daemon's TOML.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorScaling {
    /// The frame id (default 0x120).
    pub can_id: u32,
    /// Encoder counts → motor angle (rad).
    pub encoder: Linear,
    /// Spring potentiometer ADC → spring force (N).
    pub spring: Linear,
    /// Joint potentiometer ADC → joint angle (rad).
    pub joint: Linear,
    /// ADC readings outside these (inclusive) bounds mean a broken wire or a saturated pot.
    pub spring_adc_range: (u16, u16),
    pub joint_adc_range: (u16, u16),
}

/// Invalid sensor parameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SensorParamError {
    #[error("sensor frame id {0:#x} is not a standard 11-bit id")]
    BadId(u32),
    #[error("{0} scaling must be finite with a non-zero scale")]
    BadScaling(&'static str),
    #[error("{0} ADC range is empty or exceeds the signal's width")]
    BadRange(&'static str),
}

impl SensorScaling {
    pub fn validate(&self, layout: &SensorLayout) -> Result<(), SensorParamError> {
        if self.can_id > crate::io::can::frame::STD_ID_MAX {
            return Err(SensorParamError::BadId(self.can_id));
        }
        for (name, l) in [
            ("encoder", self.encoder),
            ("spring", self.spring),
            ("joint", self.joint),
        ] {
            if !l.valid() {
                return Err(SensorParamError::BadScaling(name));
            }
        }
        for (name, (lo, hi), spec) in [
            ("spring", self.spring_adc_range, layout.spring),
            ("joint", self.joint_adc_range, layout.joint),
        ] {
            if lo > hi || u64::from(hi) > spec.max_unsigned() {
                return Err(SensorParamError::BadRange(name));
            }
        }
        Ok(())
    }
}

/// A decoded sample in SI units.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SensorMeasurement {
    pub raw: RawSample,
    pub motor_angle_rad: f64,
    pub spring_force_n: f64,
    pub joint_angle_rad: f64,
    /// Samples missing between the previous accepted sample and this one (by the counter).
    pub lost_before: u16,
}

/// Why a sensor frame was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SensorError {
    #[error("frame id {0:#x} is not the sensor board's")]
    WrongId(u32),
    #[error("sensor frame has {got} bytes, expected {expected}")]
    WrongLength { got: usize, expected: usize },
    #[error("sample counter {0} repeated")]
    Repeated(u8),
    #[error("spring potentiometer ADC {0} out of range")]
    SpringOutOfRange(u16),
    #[error("joint potentiometer ADC {0} out of range")]
    JointOutOfRange(u16),
}

/// Counts kept by the decoder.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct SensorStats {
    pub accepted: u64,
    pub lost: u64,
    pub repeated: u64,
    pub out_of_range: u64,
    pub malformed: u64,
}

/// Decodes the sample stream: counter continuity, ranges, scaling. Allocation-free.
#[derive(Clone, Debug)]
pub struct SensorDecoder {
    layout: SensorLayout,
    params: SensorScaling,
    last_counter: Option<u8>,
    stats: SensorStats,
}

impl SensorDecoder {
    pub fn new(layout: SensorLayout, params: SensorScaling) -> Result<Self, SensorParamError> {
        params.validate(&layout)?;
        Ok(Self {
            layout,
            params,
            last_counter: None,
            stats: SensorStats::default(),
        })
    }

    pub fn can_id(&self) -> u32 {
        self.params.can_id
    }

    pub fn stats(&self) -> SensorStats {
        self.stats
    }

    pub fn is_sensor_frame(&self, frame: &CanFrame) -> bool {
        !frame.is_extended() && frame.id() == self.params.can_id
    }

    /// The sample counter of a sensor frame, without decoding or accepting it.
    pub fn counter_of(&self, frame: &CanFrame) -> Option<u8> {
        self.layout.decode_raw(frame.data()).map(|r| r.counter)
    }

    /// The counter's modulus (256 for 8 bits).
    pub fn counter_modulus(&self) -> u16 {
        self.layout.counter_modulus()
    }

    /// The board restarted: the next sample's counter starts a new stream (no gap counted).
    pub fn restart(&mut self) {
        self.last_counter = None;
    }

    pub fn decode(&mut self, frame: &CanFrame) -> Result<SensorMeasurement, SensorError> {
        if !self.is_sensor_frame(frame) {
            return Err(SensorError::WrongId(frame.id()));
        }
        let Some(raw) = self.layout.decode_raw(frame.data()) else {
            self.stats.malformed += 1;
            return Err(SensorError::WrongLength {
                got: frame.len(),
                expected: usize::from(self.layout.dlc),
            });
        };
        self.decode_sample(raw)
    }

    /// A raw sample that came by another transport than the board's own frame (EtherCAT: the drive maps
    /// the board's values into its inputs): the same counter, range and scaling rules as [`Self::decode`].
    pub fn decode_sample(&mut self, raw: RawSample) -> Result<SensorMeasurement, SensorError> {
        let modulus = self.layout.counter_modulus();
        let lost_before = match self.last_counter {
            None => 0,
            Some(last) => {
                let gap = (u16::from(raw.counter) + modulus - u16::from(last)) % modulus;
                if gap == 0 {
                    self.stats.repeated += 1;
                    return Err(SensorError::Repeated(raw.counter));
                }
                gap - 1
            }
        };
        // The counter advanced: whatever the ranges say, the next gap is measured from here.
        self.last_counter = Some(raw.counter);
        self.stats.lost += u64::from(lost_before);
        let in_range = |v: u16, (lo, hi): (u16, u16)| (lo..=hi).contains(&v);
        if !in_range(raw.spring_adc, self.params.spring_adc_range) {
            self.stats.out_of_range += 1;
            return Err(SensorError::SpringOutOfRange(raw.spring_adc));
        }
        if !in_range(raw.joint_adc, self.params.joint_adc_range) {
            self.stats.out_of_range += 1;
            return Err(SensorError::JointOutOfRange(raw.joint_adc));
        }
        self.stats.accepted += 1;
        Ok(SensorMeasurement {
            raw,
            motor_angle_rad: self.params.encoder.apply(f64::from(raw.encoder_counts)),
            spring_force_n: self.params.spring.apply(f64::from(raw.spring_adc)),
            joint_angle_rad: self.params.joint.apply(f64::from(raw.joint_adc)),
            lost_before,
        })
    }
}

/// The board's side (for the simulator): physical values → the raw sample it would send, quantised like the
/// real ADCs (rounded, clamped to the signal width) and with its own wrapping counter.
#[derive(Clone, Debug)]
pub struct SensorEncoder {
    layout: SensorLayout,
    params: SensorScaling,
    counter: u8,
}

impl SensorEncoder {
    pub fn new(layout: SensorLayout, params: SensorScaling) -> Result<Self, SensorParamError> {
        params.validate(&layout)?;
        Ok(Self {
            layout,
            params,
            counter: 0,
        })
    }

    fn quantise(l: &Linear, physical: f64, max: f64, min: f64) -> f64 {
        let r = l.invert(physical).round();
        if r.is_nan() { min } else { r.clamp(min, max) }
    }

    /// The raw sample for these physical values (does not advance the counter).
    pub fn raw_from_physical(
        &self,
        motor_angle_rad: f64,
        spring_force_n: f64,
        joint_angle_rad: f64,
    ) -> RawSample {
        let adc_max = |s: SignalSpec| s.max_unsigned() as f64;
        RawSample {
            encoder_counts: Self::quantise(
                &self.params.encoder,
                motor_angle_rad,
                f64::from(i32::MAX),
                f64::from(i32::MIN),
            ) as i32,
            spring_adc: Self::quantise(
                &self.params.spring,
                spring_force_n,
                adc_max(self.layout.spring),
                0.0,
            ) as u16,
            joint_adc: Self::quantise(
                &self.params.joint,
                joint_angle_rad,
                adc_max(self.layout.joint),
                0.0,
            ) as u16,
            counter: self.counter,
        }
    }

    /// The next frame: these physical values with the current counter, then advances the counter.
    pub fn next_frame(
        &mut self,
        motor_angle_rad: f64,
        spring_force_n: f64,
        joint_angle_rad: f64,
    ) -> CanFrame {
        let raw = self.raw_from_physical(motor_angle_rad, spring_force_n, joint_angle_rad);
        self.counter = ((u16::from(self.counter) + 1) % self.layout.counter_modulus()) as u8;
        self.layout.encode(self.params.can_id, &raw)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn layout() -> SensorLayout {
        SensorLayout::from_dbc(SHIPPED_DBC).unwrap()
    }

    fn params() -> SensorScaling {
        SensorScaling {
            can_id: 0x120,
            encoder: Linear {
                scale: 1e-3,
                offset: 0.0,
            },
            spring: Linear {
                scale: 0.5,
                offset: -1024.0,
            },
            joint: Linear {
                scale: 1e-3,
                offset: -2.0,
            },
            spring_adc_range: (10, 4085),
            joint_adc_range: (10, 4085),
        }
    }

    #[test]
    fn shipped_dbc_gives_the_documented_layout() {
        let l = layout();
        assert_eq!(l.dbc_id, 0x120);
        assert_eq!(l.dlc, 8);
        assert_eq!(
            l.encoder,
            SignalSpec {
                start_bit: 0,
                bits: 32,
                signed: true
            }
        );
        assert_eq!(
            (l.spring.start_bit, l.spring.bits, l.spring.signed),
            (32, 12, false)
        );
        assert_eq!((l.joint.start_bit, l.joint.bits), (44, 12));
        assert_eq!((l.counter.start_bit, l.counter.bits), (56, 8));
    }

    #[test]
    fn byte_layout_matches_the_brief() {
        let l = layout();
        let raw = RawSample {
            encoder_counts: -2,
            spring_adc: 0xABC,
            joint_adc: 0x123,
            counter: 0x7E,
        };
        let f = l.encode(0x120, &raw);
        // encoder LE, then 12+12 bits packed LSB first, then the counter.
        assert_eq!(f.data(), &[0xFE, 0xFF, 0xFF, 0xFF, 0xBC, 0x3A, 0x12, 0x7E]);
        assert_eq!(l.decode_raw(f.data()), Some(raw));
    }

    #[test]
    fn counter_gaps_and_repeats_are_counted() {
        let l = layout();
        let mut enc = SensorEncoder::new(l, params()).unwrap();
        let mut dec = SensorDecoder::new(l, params()).unwrap();
        let f0 = enc.next_frame(0.5, 0.0, 0.0);
        let s0 = dec.decode(&f0).unwrap();
        assert_eq!(s0.lost_before, 0);
        assert!((s0.motor_angle_rad - 0.5).abs() < 1e-9);
        assert!(s0.spring_force_n.abs() < 0.5);
        // Repeat of the same frame.
        assert_eq!(dec.decode(&f0), Err(SensorError::Repeated(0)));
        // Drop two frames.
        enc.next_frame(0.0, 0.0, 0.0);
        enc.next_frame(0.0, 0.0, 0.0);
        let s3 = dec.decode(&enc.next_frame(0.0, 0.0, 0.0)).unwrap();
        assert_eq!(s3.lost_before, 2);
        // Wrap around 255 → 0 without a false gap.
        for _ in 0..300 {
            assert_eq!(
                dec.decode(&enc.next_frame(0.0, 0.0, 0.0))
                    .unwrap()
                    .lost_before,
                0
            );
        }
        let st = dec.stats();
        assert_eq!((st.lost, st.repeated, st.accepted), (2, 1, 302));
    }

    #[test]
    fn ranges_and_params_are_checked() {
        let l = layout();
        let mut dec = SensorDecoder::new(l, params()).unwrap();
        let raw = RawSample {
            spring_adc: 4095,
            joint_adc: 100,
            ..RawSample::default()
        };
        assert_eq!(
            dec.decode(&l.encode(0x120, &raw)),
            Err(SensorError::SpringOutOfRange(4095))
        );
        assert_eq!(
            dec.decode(&l.encode(0x121, &raw)),
            Err(SensorError::WrongId(0x121))
        );
        let short = CanFrame::new(0x120, &[0; 7]).unwrap();
        assert!(matches!(
            dec.decode(&short),
            Err(SensorError::WrongLength { .. })
        ));
        let mut bad = params();
        bad.spring.scale = 0.0;
        assert_eq!(
            SensorDecoder::new(l, bad).err(),
            Some(SensorParamError::BadScaling("spring"))
        );
        let mut bad = params();
        bad.joint_adc_range = (0, 5000);
        assert_eq!(
            SensorDecoder::new(l, bad).err(),
            Some(SensorParamError::BadRange("joint"))
        );
    }

    #[test]
    fn layout_errors_name_the_problem() {
        let be = SHIPPED_DBC.replace("56|8@1+", "56|8@0+");
        assert!(matches!(
            SensorLayout::from_dbc(&be),
            Err(LayoutError::BigEndian("SampleCounter"))
        ));
        let missing = SHIPPED_DBC.replace("JointPotAdc :", "JointPot :");
        assert!(matches!(
            SensorLayout::from_dbc(&missing),
            Err(LayoutError::NoSignal("JointPotAdc"))
        ));
        let wide = SHIPPED_DBC.replace("44|12@1+", "60|12@1+");
        assert!(matches!(
            SensorLayout::from_dbc(&wide),
            Err(LayoutError::DoesNotFit { .. })
        ));
        let huge = SHIPPED_DBC.replace("56|8@1+", "18446744073709551615|8@1+");
        assert!(matches!(
            SensorLayout::from_dbc(&huge),
            Err(LayoutError::DoesNotFit { .. })
        ));
    }
}
