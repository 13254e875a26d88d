//! The ego trajectory of one drive and its KITTI oxts records.
//!
//! World frame: x along the street, y to the left, z up, road surface at
//! z = 0. The IMU is kept level (roll = pitch = 0) and yaws with the path.

use std::f64::consts::{PI, TAU};

use crate::math::{Affine, Mat3, Vec3};
use crate::noise::Rng;

/// Frame interval, seconds (KITTI raw: 10 Hz).
pub const FRAME_DT: f64 = 0.1;
/// Earth radius used by the KITTI devkit / pykitti Mercator conversion, metres.
pub const EARTH_RADIUS: f64 = 6_378_137.0;
/// Standard gravity, m/s² (added to the up/z accelerations: an accelerometer
/// measures specific force).
const GRAVITY: f64 = 9.806_65;

/// A smooth, gently weaving path along the street.
#[derive(Debug, Clone)]
pub struct Trajectory {
    /// Mean speed, m/s (about 1 m per frame at 10 Hz).
    v0: f64,
    /// Speed oscillation amplitude, m/s, period and phase.
    dv: f64,
    tv: f64,
    phv: f64,
    /// Lateral position of the lane centre, m, and two weave sinusoids.
    y0: f64,
    weave: [(f64, f64, f64); 2],
    imu_height: f64,
    /// Heading of the street's x axis in the east-north-up frame, radians.
    pub heading: f64,
    /// Latitude, longitude (degrees) and altitude (m) of the first IMU position.
    pub lat0: f64,
    pub lon0: f64,
    pub alt0: f64,
}

impl Trajectory {
    pub fn random(rng: &mut Rng, imu_height: f64, lane_centre: f64) -> Self {
        Self {
            v0: rng.range(9.0, 11.0),
            dv: rng.range(0.0, 1.0),
            tv: rng.range(4.0, 8.0),
            phv: rng.range(0.0, TAU),
            y0: lane_centre,
            weave: [
                (
                    rng.range(0.15, 0.4),
                    rng.range(40.0, 80.0),
                    rng.range(0.0, TAU),
                ),
                (
                    rng.range(0.03, 0.12),
                    rng.range(14.0, 25.0),
                    rng.range(0.0, TAU),
                ),
            ],
            imu_height,
            heading: rng.range(-PI, PI),
            // Karlsruhe, where KITTI was recorded (lat ~49.0 N, lon ~8.4 E).
            lat0: rng.range(49.00, 49.03),
            lon0: rng.range(8.38, 8.46),
            alt0: rng.range(110.0, 120.0),
        }
    }

    /// Distance along the street at time `t`.
    pub fn x_at(&self, t: f64) -> f64 {
        let w = TAU / self.tv;
        self.v0 * t - self.dv / w * ((w * t + self.phv).cos() - self.phv.cos())
    }

    fn y_of_x(&self, x: f64) -> f64 {
        self.y0
            + self
                .weave
                .iter()
                .map(|&(a, l, p)| a * (TAU * x / l + p).sin())
                .sum::<f64>()
    }

    fn dy_dx(&self, x: f64) -> f64 {
        self.weave
            .iter()
            .map(|&(a, l, p)| a * TAU / l * (TAU * x / l + p).cos())
            .sum()
    }

    /// IMU position in the world and yaw (about +z, from the street axis).
    pub fn imu_state(&self, t: f64) -> (Vec3, f64) {
        let x = self.x_at(t);
        (
            Vec3::new(x, self.y_of_x(x), self.imu_height),
            self.dy_dx(x).atan(),
        )
    }

    pub fn world_from_imu(&self, t: f64) -> Affine {
        let (p, yaw) = self.imu_state(t);
        Affine::new(Mat3::rot_z(yaw), p)
    }

    /// One oxts record (the 30 values of KITTI's dataformat.txt) at time `t`.
    /// `origin` is the IMU position of the drive's first frame.
    pub fn oxts(&self, t: f64, origin: Vec3) -> [f64; 30] {
        let (p, yaw) = self.imu_state(t);
        let enu = Mat3::rot_z(self.heading);
        let d = enu.mul_vec(p - origin);
        // Invert pykitti's Mercator: tx = s*lon*pi*er/180,
        // ty = s*er*ln(tan((90+lat)*pi/360)), s = cos(lat0).
        let scale = (self.lat0 * PI / 180.0).cos();
        let mx0 = scale * self.lon0 * PI * EARTH_RADIUS / 180.0;
        let my0 = scale * EARTH_RADIUS * ((90.0 + self.lat0) * PI / 360.0).tan().ln();
        let lon = (mx0 + d.x) * 180.0 / (scale * PI * EARTH_RADIUS);
        let lat = 360.0 / PI * ((my0 + d.y) / (scale * EARTH_RADIUS)).exp().atan() - 90.0;
        let alt = self.alt0 + d.z;

        // Derivatives by central differences (h small against the path's
        // seconds-long time scales; f64 keeps them accurate to ~1e-8).
        let h = 1e-3;
        let pos = |t: f64| self.imu_state(t).0;
        let yaw_at = |t: f64| self.imu_state(t).1;
        let vel_w = (pos(t + h) - pos(t - h)) * (0.5 / h);
        let acc_w = (pos(t + h) - pos(t) * 2.0 + pos(t - h)) * (1.0 / (h * h));
        let yaw_rate = (yaw_at(t + h) - yaw_at(t - h)) * (0.5 / h);
        let v_enu = enu.mul_vec(vel_w);
        let body = Mat3::rot_z(-yaw);
        let v_body = body.mul_vec(vel_w);
        let a_body = body.mul_vec(acc_w);
        let yaw_enu = wrap_pi(yaw + self.heading);
        [
            lat, lon, alt, 0.0, // roll
            0.0, // pitch
            yaw_enu, v_enu.y,  // vn
            v_enu.x,  // ve
            v_body.x, // vf
            v_body.y, // vl
            0.0,      // vu
            a_body.x, // ax
            a_body.y, // ay
            GRAVITY,  // az
            a_body.x, // af
            a_body.y, // al
            GRAVITY,  // au
            0.0,      // wx
            0.0,      // wy
            yaw_rate, // wz
            0.0,      // wf
            0.0,      // wl
            yaw_rate, // wu
            // pos_accuracy (m), vel_accuracy (m/s), navstat, numsats,
            // posmode, velmode, orimode: plausible values for a good RTK fix
            // (no reader is expected to act on them).
            0.05, 0.02, 4.0, 10.0, 5.0, 5.0, 6.0,
        ]
    }
}

fn wrap_pi(a: f64) -> f64 {
    let mut a = (a + PI).rem_euclid(TAU) - PI;
    if a <= -PI {
        a += TAU;
    }
    a
}

/// Formats an oxts record as KITTI does: floats then five integers.
pub fn oxts_line(v: &[f64; 30]) -> String {
    let mut parts = Vec::with_capacity(30);
    parts.push(format!("{:.13}", v[0]));
    parts.push(format!("{:.13}", v[1]));
    for x in &v[2..25] {
        parts.push(format!("{:.10}", x));
    }
    for x in &v[25..] {
        parts.push(format!("{}", *x as i64));
    }
    parts.join(" ") + "\n"
}

/// The KITTI oxts `dataformat.txt`.
pub const OXTS_DATAFORMAT: &str = "lat:   latitude of the oxts-unit (deg)
lon:   longitude of the oxts-unit (deg)
alt:   altitude of the oxts-unit (m)
roll:  roll angle (rad),    0 = level, positive = left side up,      range: -pi   .. +pi
pitch: pitch angle (rad),   0 = level, positive = front down,        range: -pi/2 .. +pi/2
yaw:   heading (rad),       0 = east,  positive = counter clockwise, range: -pi   .. +pi
vn:    velocity towards north (m/s)
ve:    velocity towards east (m/s)
vf:    forward velocity, i.e. parallel to earth-surface (m/s)
vl:    leftward velocity, i.e. parallel to earth-surface (m/s)
vu:    upward velocity, i.e. perpendicular to earth-surface (m/s)
ax:    acceleration in x, i.e. in direction of vehicle front (m/s^2)
ay:    acceleration in y, i.e. in direction of vehicle left (m/s^2)
az:    acceleration in z, i.e. in direction of vehicle top (m/s^2)
af:    forward acceleration (m/s^2)
al:    leftward acceleration (m/s^2)
au:    upward acceleration (m/s^2)
wx:    angular rate around x (rad/s)
wy:    angular rate around y (rad/s)
wz:    angular rate around z (rad/s)
wf:    angular rate around forward axis (rad/s)
wl:    angular rate around leftward axis (rad/s)
wu:    angular rate around upward axis (rad/s)
pos_accuracy:  velocity accuracy (north/east in m)
vel_accuracy:  velocity accuracy (north/east in m/s)
navstat:       navigation status (see navstat_to_string)
numsats:       number of satellites tracked by primary GPS receiver
posmode:       position mode of primary GPS receiver (see gps_mode_to_string)
velmode:       velocity mode of primary GPS receiver (see gps_mode_to_string)
orimode:       orientation mode of primary GPS receiver (see gps_mode_to_string)
";

/// `YYYY-MM-DD HH:MM:SS.nnnnnnnnn` for a time of day in nanoseconds.
pub fn timestamp(date: &str, nanos_of_day: u64) -> String {
    let secs = nanos_of_day / 1_000_000_000;
    let ns = nanos_of_day % 1_000_000_000;
    format!(
        "{date} {:02}:{:02}:{:02}.{ns:09}",
        secs / 3600 % 24,
        secs / 60 % 60,
        secs % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamps_look_like_kitti() {
        let t = 13 * 3600 + 2 * 60 + 25;
        assert_eq!(
            timestamp("2011-09-26", t * 1_000_000_000 + 964_389_445),
            "2011-09-26 13:02:25.964389445"
        );
    }

    #[test]
    fn speed_is_about_one_metre_per_frame() {
        let tr = Trajectory::random(&mut Rng::new(3), 0.93, -1.75);
        let step = tr.x_at(FRAME_DT) - tr.x_at(0.0);
        assert!((0.75..1.25).contains(&step), "{step}");
    }

    #[test]
    fn wrap_pi_range() {
        for a in [-7.0, -PI, 0.0, PI, 4.0, 10.0] {
            let w = wrap_pi(a);
            assert!(w > -PI - 1e-12 && w <= PI + 1e-12, "{a} -> {w}");
            assert!(((w - a) / TAU - ((w - a) / TAU).round()).abs() < 1e-12);
        }
    }
}
