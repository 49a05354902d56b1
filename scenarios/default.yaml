# The default shelfpick scenario: pick the folded T-shirt out of bin_H (middle column, row G-I, at the
# humanoid's chest), with two items beside it, a tissue box behind it and one item in each
# neighbouring bin.
# Schema: shelfpick.scenarios.schema.Scenario (unknown keys are errors). Units: meters, degrees, seconds.
name: default
random_seed: 7
output_dir: out/default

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
    # Placed, not dropped: the 0.20 m gripper closes across the shirt's 0.17 m width only when it
    # lies lengthwise, and the neighbours stand clear of the hand's way in (the shirt's sides).
    - name: cherokee_easy_tee_shirt
      X_BinItem:
        translation: [0.06, -0.025, -0.0975]
        rotation: !Rpy { deg: [0.0, 0.0, 0.0] }
    - name: crayola_24_ct
      X_BinItem:
        translation: [-0.06, 0.125, -0.0750]
        rotation: !Rpy { deg: [90.0, 0.0, 0.0] }
    - name: expo_dry_erase_board_eraser
      X_BinItem:
        translation: [0.10, 0.12, -0.0825]
        rotation: !Rpy { deg: [90.0, 0.0, 0.0] }
    - name: kleenex_tissue_box
      X_BinItem:
        translation: [-0.135, -0.025, -0.0575]
        rotation: !Rpy { deg: [0.0, 0.0, 0.0] }
  bin_G:
    - name: i_am_a_bunny_book
      X_BinItem:
        translation: [0.0, 0.0, -0.108]
        rotation: !Rpy { deg: [0.0, 0.0, 90.0] }
  bin_I:
    - name: dove_beauty_bar

target:
  item: cherokee_easy_tee_shirt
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

# The paper's 12 views: legs lowered 150/100/50/0 mm, 3 head pitches 15 deg apart about the pitch
# that centers the bin.
look_around:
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
