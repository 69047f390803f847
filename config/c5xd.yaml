# c5xd daemon configuration (every option shown with its default).
# Run: c5xd --config config/c5xd.yaml   (command-line flags override these)

server:
  host: 127.0.0.1          # a non-loopback address needs auth.api_keys or auth.trusted_networks
  port: 7350               # clear of Moonraker (7125) and OctoPrint (5000)
  # Browsers must address the daemon by an IP, localhost, this machine's name or one listed
  # here (a DNS-rebinding page sends its own name); "*" for any, behind a proxy that checks it.
  allowed_hosts: []        # e.g. [printer.lan, "*.example.lan"]
  # Web pages of other origins allowed to call the API (the daemon's own dashboard always is).
  allowed_origins: []      # e.g. ["http://octopi.local", "http://*.lan:8080"]
  # A connection that has not sent a whole request head this long after it opened or after
  # its last answer is closed; connections held at once, from one address and in all (kept
  # under the descriptor limit less what the print needs).
  header_timeout: 10.0     # s
  # A request body that sends nothing for this long between two reads is answered 408.
  body_timeout: 60.0       # s
  max_connections: 512
  max_connections_per_client: 64

printer:
  port: null               # /dev/ttyACM0, or socket://host:port; null = the built-in simulator
  baud: 115200
  in_flight: 4             # lines in flight before waiting for an ok
  timeout: 10.0            # s of silence: the line is lost, the firmware hung (not ready)
  stall_timeout: 120.0     # s without a job line accepted (busy, wait, polls are no progress)
  motion_ahead: 2.0        # s of planned motion sent ahead of the machine: what a pause waits for
  # A Klipper printer behind Moonraker instead of a serial port (--moonraker URL; machine:
  # klipper-5axis): jobs are uploaded to Moonraker's gcodes/c5xd/ and printed by Klipper.
  #   moonraker: {url: http://printer.local:7125, api_key: null}
  # docs/moonraker.md says what c5xd does there and what the printer.cfg needs.
  moonraker: null

simulator:
  enabled: false           # true (or --simulate): the simulator even when printer.port is set
  speed: 1.0               # moves, dwells and heating run this many times faster (--sim-speed)
  dialect: rrf             # rrf or marlin
  part: null               # the part really on the platter (a mesh in the job's mesh frame, placed
                           # as the job says), which the simulated probe touches (--sim-part);
                           # null: the job's own mesh

# The machine model: a bundled machine's name (`c5x machines` lists them) or a kinematics YAML
# file; a relative path is looked up next to this file, then in the current folder.
machine: e3d-toolchanger

state_dir: ~/.local/state/c5xd   # the database and the job files (--state-dir)

auth:
  api_keys: []             # sent as X-Api-Key (slicers' OctoPrint upload) or Authorization: Bearer
  trusted_networks: []     # CIDR, e.g. [192.168.1.0/24]: no key needed from there

limits:
  max_upload_mb: 200       # a whole submission (mesh + boundary + settings, or G-code)
  max_settings_kb: 64
  max_json_kb: 1024        # a JSON request body (counted as it streams in)
  max_gcode_line_kb: 64    # one line of an uploaded G-code file
  disk_reserve_mb: 32      # free space an upload must leave (database, print records): else 507

queue:
  autostart: false         # false: each job waits at ready until started (review, then print);
                           # true: the queue prints one job after another by itself

slicing:
  workers: 1               # conformal jobs sliced at once, each in its own process
  start_method: forkserver # or spawn
  nice: 10                 # CPU priority of the slicing workers below the daemon's own
  time_limit_s: 1800       # a slicing that takes longer fails
  max_checks: 2            # submission checks (mesh + boundary, G-code) at once, each a process
  max_waiting_checks: 16   # more waiting than this: 429, come back later
