# A target no view can see: a board eraser lying right behind a tissue box in bin_H. The active
# look-around finds nothing, moves the tissue box aside within the bin (a declutter move), looks
# again and picks the eraser.
# Schema: shelfpick.scenarios.schema.Scenario (unknown keys are errors). Units: meters, degrees, seconds.
name: hidden_target
random_seed: 11
output_dir: out/hidden_target

# The shelf's frame: z up, z = 0 at the bottom of its feet, picking face toward its +x.
X_WShelf:
  translation: [0.0, 0.0, 0.0]
  rotation: !Rpy { deg: [0.0, 0.0, 0.0] }

# The humanoid stands 0.71 m in front of the picking face (x = 0.436), turned to face -x.
robot:
  base_x_m: 1.15
  base_y_m: 0.0
  base_yaw_deg: 180.0

# Bin name -> items. An item without X_BinItem gets a random drop pose (from random_seed) and falls
# to rest; X_BinItem (the item's pose in the bin frame: at the center of the bin's free inside,
# x toward the picking face, z up) places it instead.
bin_contents:
  bin_H:
    # The tissue box (0.115 m wide, 0.11 m tall) stands in front of the eraser (0.06 m wide,
    # 0.04 m tall), both in the bin's left half; its right half is free floor.
    - name: kleenex_tissue_box
      X_BinItem:
        translation: [0.02, -0.06, -0.0585]
        rotation: !Rpy { deg: [0.0, 0.0, 0.0] }
    - name: expo_dry_erase_board_eraser
      X_BinItem:
        translation: [-0.12, -0.06, -0.0935]
        rotation: !Rpy { deg: [0.0, 0.0, 0.0] }
  bin_G:
    - name: i_am_a_bunny_book
      X_BinItem:
        translation: [0.0, 0.0, -0.108]
        rotation: !Rpy { deg: [0.0, 0.0, 90.0] }

target:
  item: expo_dry_erase_board_eraser
  bin: bin_H

# An open tote on a pedestal at the robot's left-front.
ordered_place:
  p_WToteBottom_m: [1.0, -0.6, 0.7]
  size_m: [0.3, 0.4, 0.12]
  wall_thickness_m: 0.01

# 5 ms steps with the 'similar' convex contact approximation: resting items stay put (with 'sap'
# above 2 ms, items standing in the bins tip over), at less than half the cost of 2 ms steps.
plant_config:
  time_step: 0.005
  discrete_contact_approximation: similar

# The head RGB-D camera (Drake's CameraConfig); it is attached to the humanoid's head camera frame.
camera:
  name: head_camera
  width: 640
  height: 480
  focal: !FovDegrees { y: 45.0 }
  z_near: 0.2
  z_far: 3.0
  fps: 30.0
  renderer_name: vtk
  renderer_class: RenderEngineVtk

map:
  voxel_size_m: 0.005
  num_labels: 40
  target_only: false
  p_min: 0.12
  p_max: 0.97
  p_miss: 0.4
  carve_free_space: true

# The target's segment: its occupied shell and the solid under it (what the reach aims at).
target_segment:
  solid_completion: true

# The active look-around: next-best views, a declutter move when the target is hidden.
look_around:
  mode: active
  standing_heights_lowered_m: [0.15, 0.10, 0.05, 0.0]
  head_pitch_offsets_deg: [-15.0, 0.0, 15.0]
  head_yaw_toward_bin: true
  settle_before_view_s: 1.0

gating:
  max_speed_m_per_s: 0.01
  max_angular_speed_rad_per_s: 0.02
  dwell_s: 0.3

visualization:
  meshcat: true
  record_html: true

settle_time_s: 1.0
