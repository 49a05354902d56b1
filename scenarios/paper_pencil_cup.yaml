# Paper pick 2: the black mesh pencil cup standing deep at the back of bin_G (left column as seen
# from the front, chest height), a joke book lying in front of it and a toothbrush beside it.
# Schema: shelfpick.scenarios.schema.Scenario (unknown keys are errors). Units: meters, degrees, seconds.
name: paper_pencil_cup
random_seed: 12
output_dir: out/paper_pencil_cup

X_WShelf:
  translation: [0.0, 0.0, 0.0]
  rotation: !Rpy { deg: [0.0, 0.0, 0.0] }

robot:
  base_x_m: 1.15
  base_y_m: 0.0
  base_yaw_deg: 180.0

# Poses in the bin frame (center of the bin's free inside, x toward the picking face, z up; the
# bins of rows G-I are 0.227 m tall, so the floor is at z = -0.1135).
bin_contents:
  bin_G:
    - name: rolodex_jumbo_pencil_cup
      X_BinItem:
        translation: [-0.14, -0.005, -0.0415]
        rotation: !Rpy { deg: [0.0, -90.0, 0.0] }
    - name: laugh_out_loud_joke_book
      X_BinItem:
        translation: [0.05, -0.005, -0.1080]
        rotation: !Rpy { deg: [0.0, 0.0, 0.0] }
    - name: oral_b_toothbrush_green
      X_BinItem:
        translation: [-0.10, 0.115, -0.0995]
        rotation: !Rpy { deg: [0.0, 0.0, 0.0] }
  bin_H:
    - name: crayola_24_ct

target:
  item: rolodex_jumbo_pencil_cup
  bin: bin_G

# An open tote on a pedestal at the robot's left-front.
ordered_place:
  p_WToteBottom_m: [1.0, -0.6, 0.7]
  size_m: [0.3, 0.4, 0.12]
  wall_thickness_m: 0.01

plant_config:
  time_step: 0.005
  discrete_contact_approximation: similar

# The head RGB-D camera (Drake's CameraConfig); it is attached to the humanoid's head camera frame.
# 320 x 240, the FCN's training resolution (and a pick well inside 5 minutes of wall time).
camera:
  name: head_camera
  width: 320
  height: 240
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
