# Parameters of `monsterpp ros2` (docs: ROS 2 node). Use: monsterpp ros2 --ros-args --params-file FILE
/**:
  ros__parameters:
    # model
    weights: "default"  # a release name (monsterpp weights list), a weights file, or default (the embedded model)
    runtime: "torch"  # torch (eager PyTorch, CPU or GPU), onnxruntime or openvino (the exported graph on the CPU, exported once and cached)
    precision: "fp32"  # fp32, bf16 (fast on CPUs with AMX), int8 (openvino)
    device: "auto"  # auto (cuda if available), cpu, cuda, cuda:N (runtime torch)
    threads: 0  # CPU threads of the runtime (0: all cores)
    iters: 0  # refinement iterations (0: the model's)
    until: 0.0  # MonSter++: stop the stereo-only iterations once the mean update is below this many pixels (0: off)
    time_budget: 0.0  # MonSter++: as many stereo-only iterations as fit in this many milliseconds per pair (0: off)
    max_disp: 0  # maximum disparity in pixels (0: the model's)
    max_memory: "auto"  # peak memory budget of a pair (4G, 512M; auto: this machine's memory; none): a larger pair runs in row strips that fit, or is refused in one line
    scale: 1.0  # shrink the views by this factor before the network, for speed; the outputs are at the shrunk size, with a depth/camera_info to match
    warm_start: true  # start each pair from the previous output's disparity
    # geometry (instead of camera_info)
    calib: ""  # calibration file of the rectified pair (as predict --calib); replaces camera_info
    focal: 0.0  # focal length in pixels, with baseline; replaces camera_info
    baseline: 0.0  # baseline in metres, with focal
    doffs: 0.0  # cx_right - cx_left in pixels, with focal
    # inputs
    rectify: false  # the inputs are left/image_raw and right/image_raw: rectify them with their camera_info (distortion, R, P) first
    compressed: false  # subscribe to the images' .../compressed topics (sensor_msgs/CompressedImage, jpeg or png)
    sync_tolerance: 0.0  # pair a left and a right image whose stamps are at most this many seconds apart (0: equal stamps)
    qos: "sensor_data"  # QoS of the image and camera_info subscriptions
    qos_depth: 5  # queue depth of the subscriptions
    width: 0  # prepare the network for images this wide at start (0: when the first camera_info comes)
    height: 0  # with width: the images' height
    # outputs
    publish_depth: true  # publish depth (32FC1, m, NaN where none) and depth/camera_info
    publish_points: false  # publish points2 (sensor_msgs/PointCloud2, xyz + rgb)
    publish_confidence: false  # publish confidence (32FC1, 0..1)
    lr_check: false  # multiply the confidence by a left-right check (a second pass)
    max_depth: 0.0  # no depth or points beyond this many metres (0: no limit)
    min_confidence: 0.0  # no depth or points where the confidence is below this (0: keep all)
    # adaptation while streaming
    adapt: false  # adapt the model to the camera without labels as pairs stream, after each pair is published (runtime torch; docs: adapting to your cameras)
    adapt_out: "adapted.safetensors"  # where the adapted weights are saved (atomically) when the node stops and every 100 steps; load them next time with weights
    adapt_share: 0.4  # adapt while the time spent adapting is below this share of the node's time (the output rate stays near 1 - share of the rate without adapt)
    adapt_every: 0  # instead: one adaptation step every this many pairs (0: by adapt_share)
    # status
    diagnostics_period: 1.0  # seconds between /diagnostics messages (0: none)
    log_period: 10.0  # seconds between status lines in the log (0: none)
    warn_period: 5.0  # a repeated warning is logged at most once in this many seconds
    match_timeout: 2.0  # seconds without a pair, while images arrive, before a warning says why (a right image that never matches, a camera that is silent)
