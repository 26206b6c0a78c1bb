// Every parameter of `wami simulate`, with its default (the "demo" preset is the default), and the
// presets. Units: metres, seconds, degrees in fields named *_deg, pixels in *_px.
// The same dotted names work on the command line (--orbit.frames 30) and in a JSON config file
// ({"orbit": {"frames": 30}}); docs/simulator.md lists them all.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

namespace wami {

struct SimSceneOptions {
  double centre_lat_deg = 39.9612;     // scene centre latitude (Columbus, Ohio)
  double centre_lon_deg = -82.9988;    // scene centre longitude
  std::string crs = "EPSG:32617";      // projected CRS of every product (WGS 84 / UTM 17N)
  double ground_height_m = 200.0;      // mean terrain height above the WGS84 ellipsoid
  double size_m = 500.0;               // side of the built-up square (roads, buildings)
  double margin_m = 350.0;             // open terrain around the built-up square, each side
  double terrain_relief_m = 8.0;       // peak-to-peak height of the rolling terrain
  double terrain_wavelength_m = 450.0; // dominant wavelength of the terrain
  double terrain_spacing_m = 3.0;      // terrain mesh post spacing
  double block_m = 100.0;              // road grid pitch (centre line to centre line)
  double road_width_m = 12.0;          // carriageway width, two lanes
  double sidewalk_width_m = 3.0;       // sidewalk on each side of every road
  double building_min_height_m = 5.0;  // lowest building (eaves above its lowest ground)
  double building_max_height_m = 60.0; // tallest building
  double pitched_roof_fraction = 0.3;  // share of low buildings with a gable roof (houses: twice that)
  double residential_fraction = 0.5;   // share of building blocks away from downtown filled with small houses
  double uniform_roof_fraction = 0.5;  // share of flat roofs with no texture at all
  double parking_fraction = 0.15;      // share of blocks that are parking lots
  double park_fraction = 0.12;         // share of blocks that are parks (grass and trees)
  int stacks = 2;                      // thin exhaust stacks (in an industrial block)
  double stack_min_height_m = 80.0;    // stack heights are uniform in [min, max]
  double stack_max_height_m = 120.0;
  double stack_radius_m = 2.5;         // stack radius at the base (tapers to 70 % at the top)
  bool stadium = true;                 // a stadium bowl over 2 x 2 blocks
  double stadium_height_m = 22.0;      // rim height of the stands
  double trees_per_hectare = 20.0;     // mean tree density (parks get five times more)
  bool construction_site = true;       // a block whose geometry differs between LIDAR and imagery epochs
  void Check() const;
  template <class V> void VisitFields(V& v) {
    v("centre_lat_deg", centre_lat_deg, "scene centre latitude, degrees");
    v("centre_lon_deg", centre_lon_deg, "scene centre longitude, degrees");
    v("crs", crs, "projected CRS of every product");
    v("ground_height_m", ground_height_m, "mean terrain height above the WGS84 ellipsoid");
    v("size_m", size_m, "side of the built-up square");
    v("margin_m", margin_m, "open terrain around the built-up square, each side");
    v("terrain_relief_m", terrain_relief_m, "peak-to-peak height of the rolling terrain");
    v("terrain_wavelength_m", terrain_wavelength_m, "dominant terrain wavelength");
    v("terrain_spacing_m", terrain_spacing_m, "terrain mesh post spacing");
    v("block_m", block_m, "road grid pitch");
    v("road_width_m", road_width_m, "carriageway width");
    v("sidewalk_width_m", sidewalk_width_m, "sidewalk width on each side of a road");
    v("building_min_height_m", building_min_height_m, "lowest building");
    v("building_max_height_m", building_max_height_m, "tallest building");
    v("pitched_roof_fraction", pitched_roof_fraction, "share of low buildings with gable roofs");
    v("residential_fraction", residential_fraction, "share of outer building blocks with small houses");
    v("uniform_roof_fraction", uniform_roof_fraction, "share of flat roofs with no texture");
    v("parking_fraction", parking_fraction, "share of blocks that are parking lots");
    v("park_fraction", park_fraction, "share of blocks that are parks");
    v("stacks", stacks, "number of thin exhaust stacks");
    v("stack_min_height_m", stack_min_height_m, "lowest stack");
    v("stack_max_height_m", stack_max_height_m, "tallest stack");
    v("stack_radius_m", stack_radius_m, "stack base radius");
    v("stadium", stadium, "build a stadium bowl");
    v("stadium_height_m", stadium_height_m, "stadium rim height");
    v("trees_per_hectare", trees_per_hectare, "mean tree density");
    v("construction_site", construction_site, "a block that changes between the LIDAR and imagery epochs");
  }
};

struct SimOrbitOptions {
  double altitude_agl_m = 2134.0;     // flying height above the scene's mean ground (7000 ft)
  double radius_m = 1500.0;           // orbit radius (semi-major axis when elliptical)
  double axis_ratio = 1.0;            // minor / major axis; 1 = circle
  double speed_mps = 40.0;            // ground speed
  double frame_rate_hz = 0.255;       // frames per second (demo: 60 frames over one orbit)
  int frames = 60;                    // number of frames
  double start_azimuth_deg = 180.0;   // position of the first frame, clockwise from north about the centre
  bool clockwise = true;              // orbit direction seen from above
  double aim_jitter_m = 3.0;          // slow wander of the aim point around the scene centre
  double start_time_s = 43200.0;      // time of the first frame (seconds of the day, UTC)
  void Check() const;
  template <class V> void VisitFields(V& v) {
    v("altitude_agl_m", altitude_agl_m, "flying height above the mean ground");
    v("radius_m", radius_m, "orbit radius (semi-major axis)");
    v("axis_ratio", axis_ratio, "minor/major axis ratio, 1 = circle");
    v("speed_mps", speed_mps, "ground speed");
    v("frame_rate_hz", frame_rate_hz, "frames per second");
    v("frames", frames, "number of frames");
    v("start_azimuth_deg", start_azimuth_deg, "azimuth of the first frame about the centre");
    v("clockwise", clockwise, "orbit clockwise seen from above");
    v("aim_jitter_m", aim_jitter_m, "wander of the aim point");
    v("start_time_s", start_time_s, "time of the first frame, seconds of the day");
  }
};

struct SimSensorOptions {
  int width = 1024;                      // image width, pixels
  int height = 768;                      // image height, pixels
  double focal_px = 6500.0;              // true focal length
  double principal_offset_x_px = 4.0;    // true principal point minus the image centre
  double principal_offset_y_px = -3.0;
  double k1 = -0.4;                      // true radial distortion (the metadata says 0)
  double k2 = 0.0;
  double pixel_pitch_um = 9.0;           // physical pixel size
  double nominal_focal_error = 0.005;    // metadata focal = true focal * (1 + this)
  double boresight_roll_deg = 0.20;      // true sensor-to-airframe misalignment (metadata: 0)
  double boresight_pitch_deg = -0.18;
  double boresight_yaw_deg = 0.10;
  int samples_per_axis = 2;              // area sampling: n x n stratified jittered rays per pixel
  double exposure_dn = 150.0;            // grey level of radiance 1 at gain 1 (CLIF frames are dark)
  double full_well_e = 20000.0;          // electrons at 255 grey levels (shot noise)
  double read_noise_e = 20.0;            // read noise, electrons RMS
  double offset_dn = 6.0;                // mean dark offset, grey levels
  double gain_drift = 0.04;              // RMS relative per-frame gain drift
  double offset_drift_dn = 2.0;          // RMS per-frame offset drift
  void Check() const;
  template <class V> void VisitFields(V& v) {
    v("width", width, "image width, pixels");
    v("height", height, "image height, pixels");
    v("focal_px", focal_px, "true focal length, pixels");
    v("principal_offset_x_px", principal_offset_x_px, "true principal point minus image centre, x");
    v("principal_offset_y_px", principal_offset_y_px, "true principal point minus image centre, y");
    v("k1", k1, "true radial distortion k1");
    v("k2", k2, "true radial distortion k2");
    v("pixel_pitch_um", pixel_pitch_um, "pixel size, micrometres");
    v("nominal_focal_error", nominal_focal_error, "relative error of the metadata focal length");
    v("boresight_roll_deg", boresight_roll_deg, "true boresight error, roll");
    v("boresight_pitch_deg", boresight_pitch_deg, "true boresight error, pitch");
    v("boresight_yaw_deg", boresight_yaw_deg, "true boresight error, yaw");
    v("samples_per_axis", samples_per_axis, "area sampling, n x n rays per pixel");
    v("exposure_dn", exposure_dn, "grey level of radiance 1");
    v("full_well_e", full_well_e, "electrons at 255 grey levels");
    v("read_noise_e", read_noise_e, "read noise, electrons");
    v("offset_dn", offset_dn, "dark offset, grey levels");
    v("gain_drift", gain_drift, "RMS relative gain drift per frame");
    v("offset_drift_dn", offset_drift_dn, "RMS offset drift per frame");
  }
};

struct SimNavOptions {
  double gps_noise_m = 0.5;              // GPS white noise per axis, 1 sigma
  double gps_bias_m = 2.0;               // slowly varying GPS bias per axis, 1 sigma
  double gps_bias_tau_s = 300.0;         // correlation time of the GPS bias
  double ins_noise_deg = 0.01;           // INS attitude white noise per angle, 1 sigma
  double ins_bias_deg = 0.03;            // constant INS attitude bias per angle, 1 sigma
  double ins_drift_deg_per_sqrt_s = 0.005; // INS attitude random walk
  void Check() const;
  template <class V> void VisitFields(V& v) {
    v("gps_noise_m", gps_noise_m, "GPS white noise per axis");
    v("gps_bias_m", gps_bias_m, "GPS bias per axis (Gauss-Markov)");
    v("gps_bias_tau_s", gps_bias_tau_s, "GPS bias correlation time");
    v("ins_noise_deg", ins_noise_deg, "INS attitude white noise");
    v("ins_bias_deg", ins_bias_deg, "INS attitude constant bias");
    v("ins_drift_deg_per_sqrt_s", ins_drift_deg_per_sqrt_s, "INS attitude random walk");
  }
};

struct SimLightOptions {
  double sun_azimuth_deg = 150.0;    // sun azimuth, clockwise from north
  double sun_elevation_deg = 50.0;   // sun elevation above the horizon
  double ambient = 0.22;             // sky light relative to direct sun on a level surface
  double glint_gain = 6.0;           // peak specular radiance of glass and car roofs
  double glint_exponent = 200.0;     // Phong exponent of the specular lobe (narrow: a few frames)
  void Check() const;
  template <class V> void VisitFields(V& v) {
    v("sun_azimuth_deg", sun_azimuth_deg, "sun azimuth, clockwise from north");
    v("sun_elevation_deg", sun_elevation_deg, "sun elevation");
    v("ambient", ambient, "sky light relative to direct sun");
    v("glint_gain", glint_gain, "peak specular radiance");
    v("glint_exponent", glint_exponent, "specular lobe exponent");
  }
};

struct SimMoverOptions {
  int vehicles = 40;                     // vehicles driving the road graph
  int parked = 60;                       // parked vehicles (never move)
  int dismounts = 30;                    // people walking the sidewalks
  double vehicle_min_speed_mps = 3.0;    // cruise speeds are uniform in [min, max]
  double vehicle_max_speed_mps = 20.0;
  double stop_probability = 0.3;         // chance a vehicle stops at an intersection
  double dismount_min_speed_mps = 1.0;
  double dismount_max_speed_mps = 2.0;
  std::uint64_t traffic_seed = 0;        // the moving vehicles' and walkers' own random seed (0: the collection's seed);
                                         // the city and its parked cars stay: another pass over the same scene
  void Check() const;
  template <class V> void VisitFields(V& v) {
    v("vehicles", vehicles, "moving vehicles");
    v("parked", parked, "parked vehicles");
    v("dismounts", dismounts, "walking people");
    v("vehicle_min_speed_mps", vehicle_min_speed_mps, "slowest cruise speed");
    v("vehicle_max_speed_mps", vehicle_max_speed_mps, "fastest cruise speed");
    v("stop_probability", stop_probability, "chance of stopping at an intersection");
    v("dismount_min_speed_mps", dismount_min_speed_mps, "slowest walking speed");
    v("dismount_max_speed_mps", dismount_max_speed_mps, "fastest walking speed");
    v("traffic_seed", traffic_seed, "seed of the moving vehicles and walkers alone, 0 = the collection's (parked cars and city unchanged)");
  }
};

struct SimLidarOptions {
  double post_spacing_m = 2.1336;  // 7 ft posts
  double jitter = 0.5;             // uniform jitter of each post, fraction of the spacing
  double noise_m = 0.1;            // range (vertical) noise, 1 sigma
  int year = 2004;                 // LIDAR epoch (LAS header date)
  int day_of_year = 120;
  void Check() const;
  template <class V> void VisitFields(V& v) {
    v("post_spacing_m", post_spacing_m, "post spacing");
    v("jitter", jitter, "post jitter, fraction of the spacing");
    v("noise_m", noise_m, "vertical noise");
    v("year", year, "epoch year");
    v("day_of_year", day_of_year, "epoch day of year");
  }
};

struct SimReferenceOptions {
  double gsd_m = 0.5;                // reference orthophoto pixel size
  double sun_azimuth_deg = 215.0;    // another time of day
  double sun_elevation_deg = 28.0;
  double gain = 0.85;                // overall brightness relative to the imagery
  double gamma = 0.75;               // non-linear tone curve
  double vegetation_inversion = 0.7; // 0: vegetation as in the imagery, 1: fully reversed (another season)
  void Check() const;
  template <class V> void VisitFields(V& v) {
    v("gsd_m", gsd_m, "orthophoto pixel size");
    v("sun_azimuth_deg", sun_azimuth_deg, "sun azimuth of the reference epoch");
    v("sun_elevation_deg", sun_elevation_deg, "sun elevation of the reference epoch");
    v("gain", gain, "brightness relative to the imagery");
    v("gamma", gamma, "tone curve exponent");
    v("vegetation_inversion", vegetation_inversion, "reversal of vegetation brightness");
  }
};

struct SimTruthOptions {
  double dsm_gsd_m = 0.5;          // truth DSM and class raster pixel size
  double ortho_gsd_m = 0.5;        // truth orthophoto pixel size
  double product_margin_m = 100.0; // LIDAR, orthophotos and truth rasters cover the built-up square plus this
  void Check() const;
  template <class V> void VisitFields(V& v) {
    v("product_margin_m", product_margin_m, "margin of the LIDAR/ortho/truth tiles around the built-up square");
    v("dsm_gsd_m", dsm_gsd_m, "truth DSM pixel size");
    v("ortho_gsd_m", ortho_gsd_m, "truth orthophoto pixel size");
  }
};

struct SimulateOptions {
  std::uint64_t seed = 1;  // every random choice follows from it
  SimSceneOptions scene;
  SimOrbitOptions orbit;
  SimSensorOptions sensor;
  SimNavOptions nav;
  SimLightOptions light;
  SimMoverOptions movers;
  SimLidarOptions lidar;
  SimReferenceOptions reference;
  SimTruthOptions truth;

  void Check() const;  // throws InvalidOption naming the field and its bounds
  template <class V> void VisitFields(V& v) {
    v("seed", seed, "random seed");
    v.Section("scene", scene);
    v.Section("orbit", orbit);
    v.Section("sensor", sensor);
    v.Section("nav", nav);
    v.Section("light", light);
    v.Section("movers", movers);
    v.Section("lidar", lidar);
    v.Section("reference", reference);
    v.Section("truth", truth);
  }

  // "demo" (the defaults: 60 frames of 1024 x 768 over 500 x 500 m), "test" (tiny, seconds) or "clif"
  // (4016 x 2672 frames, one ~900-frame orbit at 2 Hz). Throws InvalidOption for another name.
  static SimulateOptions Preset(const std::string& name);
};

// The preset, then the JSON config file (if any), then `overrides` (dotted name -> text, e.g. from the
// command line), then Check(). Throws InvalidOption naming the file or option, FileError for a file that
// cannot be read or is not JSON.
SimulateOptions ResolveSimulateOptions(const std::string& preset, const std::string& config_file,
                                       const std::vector<std::pair<std::string, std::string>>& overrides = {});

}  // namespace wami
