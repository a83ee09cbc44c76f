"""Camera files users bring to multi-view stereo, as plain numpy.

* :mod:`.colmap`: COLMAP sparse models (text and binary; cameras, images, points3D), readers and
  writers; :mod:`.colmap_convert`: pinhole cameras become :class:`View` s (distorted ones are refused
  with the undistort command), and views become COLMAP models.
* :mod:`.mvsnet`: MVSNet / DTU ``cam.txt`` and ``pair.txt``, readers and writers.
* :mod:`.selection`: automatic source-view selection and depth ranges from COLMAP points.
* :mod:`.common`: :class:`View` (``K`` (3, 3), world-to-camera ``pose`` (4, 4), float64, integer pixel
  centres), the errors, and the pinhole geometry (quaternions, resizing ``K``, (back-)projection).
"""

from .colmap import (CAMERA_MODELS, ColmapCamera, ColmapImage, ColmapModel, ColmapPoint3D, read_cameras_binary,
                     read_cameras_text, read_colmap_model, read_images_binary, read_images_text, read_points3D_binary,
                     read_points3D_text, write_cameras_binary, write_cameras_text, write_colmap_model,
                     write_images_binary, write_images_text, write_points3D_binary, write_points3D_text)
from .colmap_convert import (COLMAP_PIXEL_OFFSET, camera_from_intrinsics, colmap_intrinsics, colmap_model_from_views,
                             colmap_views, image_from_pose, undistort_command)
from .common import (CameraFormatError, UnsupportedCameraError, View, backproject, camera_center, check_intrinsics,
                     check_pose, invert_pose, project, qvec_to_rotmat, resize_intrinsics, rotmat_to_qvec)
from .mvsnet import (MVSNetCamera, cam_file_name, read_cam_txt, read_cams_folder, read_pair_txt, write_cam_txt,
                     write_pair_txt)
from .selection import (angle_weight, depth_range_from_points, score_shared_points, score_virtual_points,
                        select_source_views)

__all__ = [
    "CAMERA_MODELS", "COLMAP_PIXEL_OFFSET", "ColmapCamera", "ColmapImage", "ColmapModel", "ColmapPoint3D",
    "camera_from_intrinsics", "colmap_intrinsics", "colmap_model_from_views", "colmap_views", "image_from_pose", "read_cameras_binary",
    "read_cameras_text", "read_colmap_model", "read_images_binary", "read_images_text", "read_points3D_binary",
    "read_points3D_text", "undistort_command", "write_cameras_binary", "write_cameras_text", "write_colmap_model",
    "write_images_binary", "write_images_text", "write_points3D_binary", "write_points3D_text",
    "CameraFormatError", "UnsupportedCameraError", "View", "backproject", "camera_center", "check_intrinsics",
    "check_pose", "invert_pose", "project", "qvec_to_rotmat", "resize_intrinsics", "rotmat_to_qvec",
    "MVSNetCamera", "cam_file_name", "read_cam_txt", "read_cams_folder", "read_pair_txt", "write_cam_txt",
    "write_pair_txt", "angle_weight", "depth_range_from_points", "score_shared_points", "score_virtual_points",
    "select_source_views",
]
