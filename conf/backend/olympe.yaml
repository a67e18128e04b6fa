# A real Parrot Anafi or a Parrot Sphinx drone through Olympe, on the wall clock.
# Needs the separate drone environment (docs/real_drone.md). Use perception=learned: the
# teacher's perception, or the student's target-visibility watch (no oracle on a drone).
name: olympe
address: 192.168.42.1      # a real Anafi on its own Wi-Fi; 10.202.0.1 for a Parrot Sphinx drone
dry_run: false             # perception and control on the live stream: no take-off, no piloting
record_only: false         # the pilot flies by hand; we only record (implies dry_run and record)
confirm: true              # ask for Enter before each take-off (place the drone at the start pose)
connect_retries: 3
connect_timeout_s: 45      # give up connecting after this (Olympe 8.x itself never waits less than 45 s)
video_timeout_s: 10        # the video stream must open within this
max_tilt_deg: null         # PCMD scale: 100 % roll/pitch = this tilt; null keeps the drone's (recorded)
max_rotation_speed_dps: null  # 100 % yaw = this rate; the twin assumes drone.max_yaw_rate_deg (60)
settings_timeout_s: 5      # the drone must confirm a max_tilt_deg / max_rotation_speed_dps change
visibility_every_s: 0.25   # controller=student: check the target is in view this often (perception);
                           #   0 turns the student's lost-target rule off
first_frame_timeout_s: 10  # no video after connecting → give up before taking off
gimbal_timeout_s: 5
gimbal_settle_s: 2.0       # wait after tilting the gimbal to −flight.gimbal_deg (absolute)
land_timeout_s: 15
safety:
  max_flight_s: 90         # tracking time ceiling (the loop's own timeout is flight.termination.timeout_s)
  lost_timeout_s: 3.0      # land when the target is lost for this long (hovering meanwhile)
  stall_timeout_s: 1.0     # land when no new video frame arrives for this long
  takeoff_timeout_s: 20    # land when not hovering this long after take-off
  bounds: [30, 30, 40]     # |roll|, |pitch|, |yaw| PCMD % ever sent (paper Table 1, real flights)
  watchdog_s: 2.0          # land when a perception or control call hangs this long
  watchdog_first_s: 30     # the same for the first frame (model warm-up)
  max_piloting_failures: 3 # land after this many refused piloting commands in a row (link down)
record:
  enabled: false           # write the flight as a run (frames, telemetry, commands) for nser.label
  root: data/real          # runs go to <root>/runs/<name>; label with label.source=data/real
  name: null               # null: real_<date>_<time>_<pose>
  image_format: jpg
  jpeg_quality: 95
