//! Service side (start-up, `sead --check`). The CAN bus budget of a configuration at worst-case bit stuffing:
//! whether SYNC and every axis' inbound frames (TPDO1, sensor frame) fit between the SYNC and the collect
//! deadline, and every RPDO1 with sead's heartbeat between the deadline and the next SYNC with a margin
//! (which also carries the drives' own heartbeats, SDO and EMCY traffic). Pure arithmetic on the settings.

use std::fmt::Write;

use super::{BusSettings, Settings};

/// Bytes of the frames a cycle carries (the fixed PDO mapping of `io::canopen::pdo`).
const TPDO1_BYTES: u32 = 8;
const RPDO1_BYTES: u32 = 4;
const HEARTBEAT_BYTES: u32 = 1;
const SYNC_BYTES: u32 = 0;
/// Share of the window after the collect deadline kept free of the cyclic frames.
pub const MARGIN: f64 = 0.2;

/// Bits of a classic CAN frame with an 11-bit id and `bytes` of data at worst-case bit stuffing, 3-bit
/// interframe space included: 47 + 8·s + ⌊(34 + 8·s − 1) / 4⌋ (Davis, Burns et al., 2007).
pub const fn worst_case_bits(bytes: u32) -> u32 {
    47 + 8 * bytes + (34 + 8 * bytes - 1) / 4
}

/// What `sead --check` prints for a CAN bus, and whether it fits.
#[derive(Clone, Debug, PartialEq)]
pub struct BusBudget {
    /// The bus (its interface).
    pub bus: String,
    /// The arithmetic, one line each; the last is the verdict (with what to change when it does not fit).
    pub lines: Vec<String>,
    pub fits: bool,
    /// The collect deadlines (µs) that fit, if any do: from, to.
    pub deadline_range_us: Option<(f64, f64)>,
}

/// The budget of every CAN bus of the configuration, in order; empty for buses that are not CAN (the
/// embedded simulator, EtherCAT).
pub fn can_budgets(s: &Settings) -> Vec<BusBudget> {
    (0..s.buses.len())
        .filter_map(|b| bus_budget(s, b))
        .collect()
}

/// The first CAN bus's budget (a configuration of one bus).
pub fn can_budget(s: &Settings) -> Option<BusBudget> {
    can_budgets(s).into_iter().next()
}

/// The budget of bus `index` with the axes on it.
fn bus_budget(s: &Settings, index: usize) -> Option<BusBudget> {
    let bus = &s.buses[index];
    let BusSettings::SocketCan { iface } = &bus.transport else {
        return None;
    };
    let label = if &bus.name == iface {
        iface.clone()
    } else {
        format!("{} ({iface})", bus.name)
    };
    // Where the deadline is set: the bus's own key with several buses, the loop's otherwise.
    let deadline_key = if s.buses.len() > 1 {
        format!("bus.collect_deadline_us of bus {}", bus.name)
    } else {
        "loop.collect_deadline_us".to_string()
    };
    let axes: Vec<_> = s.axes_on(index).map(|i| &s.axes[i]).collect();
    let n = axes.len() as u32;
    let bit_us = 1e6 / f64::from(bus.bitrate);
    let us = |bits: u32| f64::from(bits) * bit_us;
    let sync = worst_case_bits(SYNC_BYTES);
    let tpdo = worst_case_bits(TPDO1_BYTES);
    let rpdo = worst_case_bits(RPDO1_BYTES);
    let hb = worst_case_bits(HEARTBEAT_BYTES);
    let sensor_bits: u32 = axes
        .iter()
        .map(|a| worst_case_bits(u32::from(a.sensor.layout.dlc)))
        .sum();
    let inbound = sync + n * tpdo + sensor_bits;
    let outbound = n * rpdo + hb;
    let period_us = s.cycle.period.as_secs_f64() * 1e6;
    let deadline_us = bus.collect_deadline.as_secs_f64() * 1e6;
    let after_us = period_us - deadline_us;
    let mut lines = Vec::new();
    let mut line = String::new();
    let _ = write!(
        line,
        "bus {label} at {} bit/s ({bit_us:.3} µs/bit), {n} axes, period {period_us:.0} µs, collect deadline {deadline_us:.0} µs; worst-case stuffed frames: SYNC {sync}, TPDO1 {tpdo}, RPDO1 {rpdo}, heartbeat {hb} bits",
        bus.bitrate
    );
    lines.push(line);
    lines.push(format!(
        "  SYNC → deadline: SYNC {sync} + {n} × TPDO1 {tpdo} + sensor frames {sensor_bits} = {inbound} bits = {:.1} µs ≤ {deadline_us:.0} µs? {}",
        us(inbound),
        yes(us(inbound) <= deadline_us)
    ));
    let room = after_us * (1.0 - MARGIN);
    lines.push(format!(
        "  deadline → next SYNC: {n} × RPDO1 {rpdo} + sead's heartbeat {hb} = {outbound} bits = {:.1} µs ≤ {:.0} % of {after_us:.0} µs = {room:.1} µs? {}",
        us(outbound),
        (1.0 - MARGIN) * 100.0,
        yes(us(outbound) <= room)
    ));
    let hb_ms = axes
        .iter()
        .map(|a| u32::from(a.drive.heartbeat_producer_ms))
        .min()
        .unwrap_or(1)
        .max(1);
    let async_us = f64::from(n) * us(hb) * period_us / (f64::from(hb_ms) * 1e3);
    lines.push(format!(
        "  the margin {:.1} µs carries the drives' heartbeats ({n} × {hb} bits every {hb_ms} ms = {async_us:.1} µs per period on average), SDO and EMCY",
        after_us - room
    ));
    // Deadlines that fit: at least the inbound time, and leaving the outbound time plus the margin.
    let from = us(inbound);
    let to = period_us - us(outbound) / (1.0 - MARGIN);
    let deadline_range_us = (from <= to).then_some((from, to));
    let fits = us(inbound) <= deadline_us && us(outbound) <= room;
    lines.push(match (fits, deadline_range_us) {
        (true, _) => format!("  fits (collect deadlines from {from:.0} to {to:.0} µs would)"),
        (false, Some((a, b))) => format!(
            "  does NOT fit: set {deadline_key} between {:.0} and {:.0}, put axes on another bus, or use EtherCAT",
            a.ceil(),
            b.floor()
        ),
        (false, None) => format!(
            "  does NOT fit at any collect deadline: {:.1} µs of cyclic frames in a {period_us:.0} µs period; put axes on another bus, raise bus.bitrate, lengthen loop.period_us, or use EtherCAT",
            from + us(outbound) / (1.0 - MARGIN)
        ),
    });
    Some(BusBudget {
        bus: label,
        lines,
        fits,
        deadline_range_us,
    })
}

impl BusBudget {
    /// The verdict line: whether it fits, and what to change when it does not.
    pub fn verdict(&self) -> &str {
        self.lines.last().map_or("", |l| l.trim())
    }
}

fn yes(b: bool) -> &'static str {
    if b { "yes" } else { "NO" }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn worst_case_frame_lengths_are_the_textbook_ones() {
        assert_eq!(worst_case_bits(0), 55);
        assert_eq!(worst_case_bits(8), 135);
        assert_eq!(worst_case_bits(1), 65);
        assert_eq!(worst_case_bits(4), 95);
    }

    fn vcan_with_axes(n: usize, deadline_us: u32) -> Settings {
        let mut text = include_str!("../../../config/vcan.toml").replace(
            "collect_deadline_us = 500",
            &format!("collect_deadline_us = {deadline_us}"),
        );
        for i in 1..=n {
            text.push_str(&format!(
                "\n[[axis]]\nname = \"j{i}\"\nnode_id = {i}\nsensor_frame_id = {}\n",
                0x120 + i
            ));
        }
        Settings::parse(&text).expect("config")
    }

    #[test]
    fn two_axes_at_1_mbit_fit_with_a_deadline_that_fits_three_do_not() {
        let two = can_budget(&vcan_with_axes(2, 620)).expect("CAN");
        assert!(two.fits, "{:#?}", two.lines);
        let (from, to) = two.deadline_range_us.expect("a range");
        // SYNC 55 + 2 × (135 + 135) = 595 bits; 2 × 95 + 65 = 255 bits over 80 % of the rest.
        assert!((from - 595.0).abs() < 1e-9 && (to - (1000.0 - 255.0 / 0.8)).abs() < 1e-9);
        let early = can_budget(&vcan_with_axes(2, 500)).expect("CAN");
        assert!(!early.fits);
        assert!(
            early
                .lines
                .last()
                .is_some_and(|l| l.contains("between 595 and 681")),
            "{:#?}",
            early.lines
        );
        let three = can_budget(&vcan_with_axes(3, 900)).expect("CAN");
        assert!(
            !three.fits && three.deadline_range_us.is_none(),
            "{:#?}",
            three.lines
        );
        assert!(
            three
                .lines
                .iter()
                .any(|l| l.contains("at any collect deadline") && l.contains("EtherCAT"))
        );
        assert!(three.lines[0].starts_with("bus vcan0 at 1000000 bit/s"));
    }

    #[test]
    fn only_can_buses_have_a_budget() {
        let sim = Settings::parse(include_str!("../../../config/sim.toml")).expect("sim");
        assert_eq!(can_budget(&sim), None);
        let one =
            can_budget(&Settings::parse(include_str!("../../../config/vcan.toml")).expect("vcan"));
        assert!(one.expect("CAN").fits);
    }
}
