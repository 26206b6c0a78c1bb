#include "wami/simulate/sim_options.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/core/option_fields.h"

namespace wami {

namespace {
void Range(double value, double lo, double hi, const char* name) {
  if (!(value >= lo && value <= hi) || !std::isfinite(value))
    throw InvalidOption(fmt::format("simulate: {} must be in [{}, {}], got {}", name, lo, hi, value));
}
void Positive(double value, const char* name) {
  if (!(value > 0) || !std::isfinite(value))
    throw InvalidOption(fmt::format("simulate: {} must be > 0, got {}", name, value));
}
}  // namespace

void SimSceneOptions::Check() const {
  Range(centre_lat_deg, -80, 84, "scene.centre_lat_deg");
  Range(centre_lon_deg, -180, 180, "scene.centre_lon_deg");
  if (crs.empty()) throw InvalidOption("simulate: scene.crs must name a projected CRS, got an empty string");
  Range(ground_height_m, -500, 9000, "scene.ground_height_m");
  Range(size_m, 100, 20000, "scene.size_m");
  Range(margin_m, 0, 20000, "scene.margin_m");
  Range(terrain_relief_m, 0, 500, "scene.terrain_relief_m");
  Range(terrain_wavelength_m, 20, 1e5, "scene.terrain_wavelength_m");
  Range(terrain_spacing_m, 0.25, 50, "scene.terrain_spacing_m");
  Range(block_m, 40, 1000, "scene.block_m");
  Range(road_width_m, 4, 40, "scene.road_width_m");
  Range(sidewalk_width_m, 0.5, 10, "scene.sidewalk_width_m");
  if (road_width_m + 2 * sidewalk_width_m > 0.5 * block_m)
    throw InvalidOption(fmt::format("simulate: scene.road_width_m + 2 sidewalk_width_m ({}) must be at most half "
                                    "of scene.block_m ({})", road_width_m + 2 * sidewalk_width_m, block_m));
  if (size_m < 2 * block_m)
    throw InvalidOption(fmt::format("simulate: scene.size_m ({}) must hold at least 2 blocks of scene.block_m ({})",
                                    size_m, block_m));
  Range(building_min_height_m, 2, 500, "scene.building_min_height_m");
  Range(building_max_height_m, building_min_height_m, 800, "scene.building_max_height_m");
  Range(pitched_roof_fraction, 0, 1, "scene.pitched_roof_fraction");
  Range(uniform_roof_fraction, 0, 1, "scene.uniform_roof_fraction");
  Range(residential_fraction, 0, 1, "scene.residential_fraction");
  Range(parking_fraction, 0, 1, "scene.parking_fraction");
  Range(park_fraction, 0, 1 - parking_fraction, "scene.park_fraction");
  Range(stacks, 0, 20, "scene.stacks");
  Range(stack_min_height_m, 5, 500, "scene.stack_min_height_m");
  Range(stack_max_height_m, stack_min_height_m, 500, "scene.stack_max_height_m");
  Range(stack_radius_m, 0.3, 20, "scene.stack_radius_m");
  Range(stadium_height_m, 3, 100, "scene.stadium_height_m");
  Range(trees_per_hectare, 0, 1000, "scene.trees_per_hectare");
}

void SimOrbitOptions::Check() const {
  Range(altitude_agl_m, 50, 30000, "orbit.altitude_agl_m");
  Range(radius_m, 0, 1e5, "orbit.radius_m");
  Range(axis_ratio, 0.2, 1, "orbit.axis_ratio");
  Range(speed_mps, 1, 1000, "orbit.speed_mps");
  Range(frame_rate_hz, 0.001, 1000, "orbit.frame_rate_hz");
  Range(frames, 1, 1000000, "orbit.frames");
  Range(start_azimuth_deg, -360, 360, "orbit.start_azimuth_deg");
  Range(aim_jitter_m, 0, 1000, "orbit.aim_jitter_m");
  Range(start_time_s, 0, 1e9, "orbit.start_time_s");
}

void SimSensorOptions::Check() const {
  Range(width, 8, 20000, "sensor.width");
  Range(height, 8, 20000, "sensor.height");
  Range(focal_px, 10, 1e6, "sensor.focal_px");
  Range(principal_offset_x_px, -0.25 * width, 0.25 * width, "sensor.principal_offset_x_px");
  Range(principal_offset_y_px, -0.25 * height, 0.25 * height, "sensor.principal_offset_y_px");
  Range(k1, -5, 5, "sensor.k1");
  Range(k2, -50, 50, "sensor.k2");
  // The distortion must stay monotonic over the image, or pixels fold over.
  const double rmax2 = (0.25 * width * width + 0.25 * height * height) / (focal_px * focal_px);
  const double slope = 1 + 3 * k1 * rmax2 + 5 * k2 * rmax2 * rmax2;
  if (slope < 0.5)
    throw InvalidOption(fmt::format("simulate: sensor.k1 ({}) and sensor.k2 ({}) fold the image corners over "
                                    "(d r_distorted / d r = {:.2f} < 0.5)", k1, k2, slope));
  Positive(pixel_pitch_um, "sensor.pixel_pitch_um");
  Range(nominal_focal_error, -0.2, 0.2, "sensor.nominal_focal_error");
  Range(boresight_roll_deg, -10, 10, "sensor.boresight_roll_deg");
  Range(boresight_pitch_deg, -10, 10, "sensor.boresight_pitch_deg");
  Range(boresight_yaw_deg, -10, 10, "sensor.boresight_yaw_deg");
  Range(samples_per_axis, 1, 8, "sensor.samples_per_axis");
  Range(exposure_dn, 1, 10000, "sensor.exposure_dn");
  Range(full_well_e, 100, 1e7, "sensor.full_well_e");
  Range(read_noise_e, 0, 1e4, "sensor.read_noise_e");
  Range(offset_dn, 0, 128, "sensor.offset_dn");
  Range(gain_drift, 0, 0.5, "sensor.gain_drift");
  Range(offset_drift_dn, 0, 50, "sensor.offset_drift_dn");
}

void SimNavOptions::Check() const {
  Range(gps_noise_m, 0, 1000, "nav.gps_noise_m");
  Range(gps_bias_m, 0, 1000, "nav.gps_bias_m");
  Range(gps_bias_tau_s, 1, 1e7, "nav.gps_bias_tau_s");
  Range(ins_noise_deg, 0, 10, "nav.ins_noise_deg");
  Range(ins_bias_deg, 0, 10, "nav.ins_bias_deg");
  Range(ins_drift_deg_per_sqrt_s, 0, 1, "nav.ins_drift_deg_per_sqrt_s");
}

void SimLightOptions::Check() const {
  Range(sun_azimuth_deg, -360, 360, "light.sun_azimuth_deg");
  Range(sun_elevation_deg, 5, 90, "light.sun_elevation_deg");
  Range(ambient, 0, 5, "light.ambient");
  Range(glint_gain, 0, 100, "light.glint_gain");
  Range(glint_exponent, 1, 1e5, "light.glint_exponent");
}

void SimMoverOptions::Check() const {
  Range(vehicles, 0, 100000, "movers.vehicles");
  Range(parked, 0, 100000, "movers.parked");
  Range(dismounts, 0, 100000, "movers.dismounts");
  Range(vehicle_min_speed_mps, 0.5, 60, "movers.vehicle_min_speed_mps");
  Range(vehicle_max_speed_mps, vehicle_min_speed_mps, 60, "movers.vehicle_max_speed_mps");
  Range(stop_probability, 0, 1, "movers.stop_probability");
  Range(dismount_min_speed_mps, 0.1, 5, "movers.dismount_min_speed_mps");
  Range(dismount_max_speed_mps, dismount_min_speed_mps, 5, "movers.dismount_max_speed_mps");
}

void SimLidarOptions::Check() const {
  Range(post_spacing_m, 0.1, 100, "lidar.post_spacing_m");
  Range(jitter, 0, 1, "lidar.jitter");
  Range(noise_m, 0, 10, "lidar.noise_m");
  Range(year, 1970, 9999, "lidar.year");
  Range(day_of_year, 1, 366, "lidar.day_of_year");
}

void SimReferenceOptions::Check() const {
  Range(gsd_m, 0.05, 100, "reference.gsd_m");
  Range(sun_azimuth_deg, -360, 360, "reference.sun_azimuth_deg");
  Range(sun_elevation_deg, 5, 90, "reference.sun_elevation_deg");
  Range(gain, 0.05, 10, "reference.gain");
  Range(gamma, 0.1, 10, "reference.gamma");
  Range(vegetation_inversion, 0, 1, "reference.vegetation_inversion");
}

void SimTruthOptions::Check() const {
  Range(dsm_gsd_m, 0.05, 100, "truth.dsm_gsd_m");
  Range(ortho_gsd_m, 0.05, 100, "truth.ortho_gsd_m");
  Range(product_margin_m, 0, 20000, "truth.product_margin_m");
}

void SimulateOptions::Check() const {
  scene.Check();
  orbit.Check();
  sensor.Check();
  nav.Check();
  light.Check();
  movers.Check();
  lidar.Check();
  reference.Check();
  truth.Check();
  const double tile = scene.size_m + 2 * std::min(scene.margin_m, truth.product_margin_m);
  const double raster_cells = std::pow(tile / std::min({truth.dsm_gsd_m, truth.ortho_gsd_m, reference.gsd_m}), 2);
  if (raster_cells > 4e8)
    throw InvalidOption(fmt::format("simulate: truth rasters would have {:.0f} cells; raise truth.dsm_gsd_m or "
                                    "truth.ortho_gsd_m", raster_cells));
}

SimulateOptions SimulateOptions::Preset(const std::string& name) {
  SimulateOptions o;
  if (name == "demo") return o;
  if (name == "test") {
    o.scene.size_m = 300;
    o.scene.margin_m = 200;
    o.scene.block_m = 100;
    o.scene.stacks = 1;
    o.scene.stadium = false;
    o.scene.terrain_spacing_m = 4;
    o.sensor.width = 256;
    o.sensor.height = 192;
    o.sensor.focal_px = 1600;
    o.orbit.frames = 6;
    o.orbit.frame_rate_hz = 0.05;  // 20 s apart: 6 frames over ~120 degrees
    o.movers.vehicles = 8;
    o.movers.parked = 6;
    o.movers.dismounts = 6;
    o.reference.gsd_m = 1.0;
    o.truth.dsm_gsd_m = 1.0;
    o.truth.ortho_gsd_m = 1.0;
    return o;
  }
  if (name == "clif") {
    o.scene.size_m = 1500;
    o.scene.margin_m = 900;
    o.scene.stacks = 3;
    o.sensor.width = 4016;
    o.sensor.height = 2672;
    o.sensor.focal_px = 8000;
    o.sensor.k1 = -0.25;
    o.orbit.radius_m = 2500;
    o.orbit.speed_mps = 35;
    o.orbit.frame_rate_hz = 2.0;
    o.orbit.frames = 900;
    o.movers.vehicles = 400;
    o.movers.parked = 600;
    o.movers.dismounts = 250;
    return o;
  }
  throw InvalidOption(fmt::format("simulate: unknown preset '{}' (demo, test, clif)", name));
}

SimulateOptions ResolveSimulateOptions(const std::string& preset, const std::string& config_file,
                                       const std::vector<std::pair<std::string, std::string>>& overrides) {
  SimulateOptions options = SimulateOptions::Preset(preset);
  const std::vector<OptionField> fields = ListFields(options);
  if (!config_file.empty()) {
    nlohmann::json j;
    try {
      j = nlohmann::json::parse(ReadFileText(config_file));
    } catch (const nlohmann::json::parse_error& e) {
      throw FileError(config_file, std::string("not valid JSON: ") + e.what());
    }
    ApplyJson(fields, j, config_file);
  }
  for (const auto& [name, text] : overrides) {
    auto it = std::find_if(fields.begin(), fields.end(), [&](const OptionField& f) { return f.name == name; });
    if (it == fields.end()) throw InvalidOption(fmt::format("simulate: unknown option '{}'", name));
    SetField(*it, text, "command line");
  }
  options.Check();
  return options;
}

}  // namespace wami
