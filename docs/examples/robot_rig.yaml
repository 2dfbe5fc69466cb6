# The fusion seed's ground robot: a 40 Hz 2D lidar and a 30 Hz depth camera on base_link.
# Read with vdbloc::SensorRig::fromYaml (vdbloc fuse --rig, vdbloc depth2cloud --rig).
base_frame: base_link
sensors:
  - name: lidar            # x forward, y left, z up
    type: lidar2d
    rate_hz: 40
    xyz: [0.13, 0.0, 0.23]
    rpy_deg: [0, 0, 0]
  - name: camera           # optical frame: z forward, x right, y down
    type: depth_camera
    rate_hz: 30
    xyz: [0.145, 0.0, 0.3]
    rpy_deg: [-90, 0, -90] # optical -> body; the mount itself is level and faces forward
