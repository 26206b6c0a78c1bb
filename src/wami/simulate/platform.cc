#include "wami/simulate/platform.h"

#include <cmath>

#include "wami/simulate/random.h"

namespace wami::sim {

namespace {
constexpr double kPi = 3.14159265358979323846;
constexpr double kGravity = 9.80665;

// A smooth zero-mean wander: three sinusoids of random period and phase, RMS about `amplitude`.
struct Wander {
  double period[3], phase[3];
  double amplitude;
  Wander(Rng& rng, double amp, double min_period, double max_period) : amplitude(amp) {
    for (int k = 0; k < 3; ++k) {
      period[k] = rng.Uniform(min_period, max_period);
      phase[k] = rng.Uniform(0, 2 * kPi);
    }
  }
  double At(double t) const {
    double v = 0;
    for (int k = 0; k < 3; ++k) v += std::sin(2 * kPi * t / period[k] + phase[k]);
    return amplitude * v * std::sqrt(2.0 / 3.0);
  }
};

// World-frame camera orientation looking from `centre` at `aim`, image top towards `velocity`.
Eigen::Matrix3d LookAt(const Eigen::Vector3d& centre, const Eigen::Vector3d& aim, const Eigen::Vector3d& velocity) {
  const Eigen::Vector3d z = (aim - centre).normalized();
  Eigen::Vector3d up = velocity - velocity.dot(z) * z;
  if (up.norm() < 1e-9) up = Eigen::Vector3d::UnitY() - z.y() * z;
  const Eigen::Vector3d y = -up.normalized();
  const Eigen::Vector3d x = y.cross(z);
  Eigen::Matrix3d world_from_cam;
  world_from_cam << x, y, z;
  return world_from_cam;
}

double WrapPi(double a) {
  while (a > kPi) a -= 2 * kPi;
  while (a <= -kPi) a += 2 * kPi;
  return a;
}
}  // namespace

Platform SimulatePlatform(const SimulateOptions& options, const ProjectedCrs& crs, const Eigen::Vector3d& world_origin,
                          const Eigen::Vector3d& aim, std::uint64_t seed) {
  const SimOrbitOptions& orbit = options.orbit;
  const SimSensorOptions& sensor = options.sensor;
  const SimNavOptions& nav = options.nav;
  Rng rng = Rng(seed).Fork(0x91a7);
  Platform p;

  // Intrinsics: truth, and the nominal values of the metadata (focal off, no distortion, centred).
  p.true_camera = Camera::Pinhole(sensor.width, sensor.height, sensor.focal_px,
                                  0.5 * (sensor.width - 1) + sensor.principal_offset_x_px,
                                  0.5 * (sensor.height - 1) + sensor.principal_offset_y_px);
  p.true_camera.params[camera_param::kK1] = sensor.k1;
  p.true_camera.params[camera_param::kK2] = sensor.k2;
  p.true_camera.pixel_pitch_m = sensor.pixel_pitch_um * 1e-6;
  p.nominal_camera = Camera::Pinhole(sensor.width, sensor.height, sensor.focal_px * (1 + sensor.nominal_focal_error),
                                     0.5 * (sensor.width - 1), 0.5 * (sensor.height - 1));
  p.nominal_camera.pixel_pitch_m = p.true_camera.pixel_pitch_m;

  // Orbit: ellipse about the aim point, parametrised by angle; speed held by integrating the arc.
  const double a = orbit.radius_m, b = orbit.radius_m * orbit.axis_ratio;
  const double dir = orbit.clockwise ? -1.0 : 1.0;  // sign of d(math angle)/dt
  const double z_flight = aim.z() + orbit.altitude_agl_m;
  const double theta0 = kPi / 2 - orbit.start_azimuth_deg * kPi / 180;  // azimuth (from north, cw) -> math angle
  auto position = [&](double theta) {
    return Eigen::Vector3d(aim.x() + a * std::cos(theta), aim.y() + b * std::sin(theta), z_flight);
  };
  auto tangent = [&](double theta) {  // d position / d theta
    return Eigen::Vector3d(-a * std::sin(theta), b * std::cos(theta), 0.0);
  };

  // Nominal mount: the rotation that makes a coordinated level turn on the nominal circle look at the
  // aim point, rounded to 0.1 degree as a designer would state it. The truth adds the boresight error.
  {
    const Eigen::Vector3d c = position(theta0), v = dir * tangent(theta0).normalized();
    const Eigen::Matrix3d world_from_cam = LookAt(c, aim, v);
    const double bank = std::atan(orbit.speed_mps * orbit.speed_mps / (kGravity * a)) * (orbit.clockwise ? 1 : -1);
    YawPitchRoll coordinated;
    coordinated.yaw = std::atan2(v.x(), v.y());
    coordinated.roll = bank;
    const Eigen::Matrix3d ned_from_world = EnuFromNed().transpose();  // grid ~ ENU here; rounding hides the rest
    const Eigen::Matrix3d body_from_cam = NedFromBody(coordinated).transpose() * ned_from_world * world_from_cam;
    Boresight mount = Boresight::FromRotation(body_from_cam * BodyFromCameraNominal().transpose());
    auto round01 = [](double r) { return DegToRad(std::round(RadToDeg(r) * 10) / 10); };
    mount.roll = round01(mount.roll);
    mount.pitch = round01(mount.pitch);
    mount.yaw = round01(mount.yaw);
    p.nominal_mount = mount;
  }
  p.boresight_error = Boresight{DegToRad(sensor.boresight_roll_deg), DegToRad(sensor.boresight_pitch_deg),
                                DegToRad(sensor.boresight_yaw_deg)};
  p.body_from_camera_true = p.boresight_error.Rotation() * p.nominal_mount.BodyFromCamera();

  // Slow wanders: aim point, flying height; radiometric drift.
  const Wander aim_x(rng, orbit.aim_jitter_m, 20, 90), aim_y(rng, orbit.aim_jitter_m, 20, 90);
  const Wander height(rng, 3.0, 30, 120);
  const Wander gain(rng, sensor.gain_drift, 15, 120), offset(rng, sensor.offset_drift_dn, 15, 120);

  // Navigation errors: GPS Gauss-Markov bias + white noise; INS constant bias + random walk + white noise.
  Eigen::Vector3d gps_bias(rng.Normal(nav.gps_bias_m), rng.Normal(nav.gps_bias_m), rng.Normal(nav.gps_bias_m));
  const double ins_bias_sigma = DegToRad(nav.ins_bias_deg);
  const Eigen::Vector3d ins_bias(rng.Normal(ins_bias_sigma), rng.Normal(ins_bias_sigma), rng.Normal(ins_bias_sigma));
  Eigen::Vector3d ins_walk = Eigen::Vector3d::Zero();
  const double duration = (orbit.frames - 1) / orbit.frame_rate_hz;
  const double walk_sigma = DegToRad(nav.ins_drift_deg_per_sqrt_s);
  const double claimed_att = std::sqrt(std::pow(DegToRad(nav.ins_noise_deg), 2) + ins_bias_sigma * ins_bias_sigma +
                                       walk_sigma * walk_sigma * duration);
  const double claimed_pos = std::hypot(nav.gps_noise_m, nav.gps_bias_m);

  double theta = theta0, t_prev = 0;
  for (int k = 0; k < orbit.frames; ++k) {
    const double t = k / orbit.frame_rate_hz;
    // Advance the orbit angle so that the ground speed is constant (RK-free: small sub-steps).
    for (double tt = t_prev; tt < t - 1e-12;) {
      const double dt = std::min(0.05, t - tt);
      theta += dir * orbit.speed_mps * dt / tangent(theta).norm();
      tt += dt;
    }
    if (k > 0) {
      const double dt = t - t_prev;
      const double decay = std::exp(-dt / nav.gps_bias_tau_s);
      for (int i = 0; i < 3; ++i) {
        gps_bias[i] = gps_bias[i] * decay + nav.gps_bias_m * std::sqrt(1 - decay * decay) * rng.Normal();
        ins_walk[i] += walk_sigma * std::sqrt(dt) * rng.Normal();
      }
    }
    t_prev = t;
    FrameTruth f;
    f.time_s = orbit.start_time_s + t;
    f.camera_centre = position(theta) + Eigen::Vector3d(0, 0, height.At(t));
    f.aim_point = aim + Eigen::Vector3d(aim_x.At(t), aim_y.At(t), 0);
    const Eigen::Vector3d velocity = dir * orbit.speed_mps * tangent(theta).normalized();
    const Eigen::Matrix3d world_from_cam = LookAt(f.camera_centre, f.aim_point, velocity);
    f.cam_from_world = Rigid3d(Eigen::Matrix3d(world_from_cam.transpose()), -world_from_cam.transpose() * f.camera_centre);

    // True airframe attitude from the camera orientation and the true mount.
    const Geodetic g = crs.GeodeticFromProjected(f.camera_centre + world_origin);
    const Eigen::Matrix3d grid_from_enu = crs.GridFromEnu(g);
    const Eigen::Matrix3d ned_from_cam = EnuFromNed().transpose() * grid_from_enu.transpose() * world_from_cam;
    const Eigen::Matrix3d ned_from_body = ned_from_cam * p.body_from_camera_true.transpose();
    f.attitude = YawPitchRollFromNedFromBody(ned_from_body);

    // Reported navigation.
    const Eigen::Vector3d white(rng.Normal(nav.gps_noise_m), rng.Normal(nav.gps_noise_m), rng.Normal(nav.gps_noise_m));
    f.gps_error_enu_m = gps_bias + white;
    const Eigen::Vector3d reported_world = f.camera_centre + grid_from_enu * f.gps_error_enu_m;
    GpsInsRecord rec;
    rec.position = crs.GeodeticFromProjected(reported_world + world_origin);
    const double w = DegToRad(nav.ins_noise_deg);
    f.ins_error_rad = ins_bias + ins_walk + Eigen::Vector3d(rng.Normal(w), rng.Normal(w), rng.Normal(w));
    rec.attitude.yaw = WrapPi(f.attitude.yaw + f.ins_error_rad[0]);
    rec.attitude.pitch = f.attitude.pitch + f.ins_error_rad[1];
    rec.attitude.roll = WrapPi(f.attitude.roll + f.ins_error_rad[2]);
    rec.position_sigma_m = Eigen::Vector3d::Constant(claimed_pos);
    rec.attitude_sigma_rad = Eigen::Vector3d::Constant(claimed_att);
    f.reported = rec;
    f.gain = 1.0 + gain.At(t);
    f.offset_dn = sensor.offset_dn + offset.At(t);
    p.frames.push_back(f);
  }
  return p;
}

}  // namespace wami::sim
