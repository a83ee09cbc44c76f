"""Launch ``monsterpp ros2`` from a ROS 2 installation (Humble, Jazzy, Kilted):

    ros2 launch $(python -c "import monsterpp.ros2 as r; print(r.LAUNCH_FILE)") namespace:=/stereo \
        params_file:=my_params.yaml

``params_file`` defaults to the ``params.yaml`` beside this file (every parameter at its default; write your own
with ``monsterpp ros2 --write-params FILE``); ``monsterpp`` is the command to run (its full path when the
package is installed in a virtual environment that the launching shell has not activated).
"""

import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.substitutions import LaunchConfiguration

HERE = os.path.dirname(os.path.abspath(__file__))


def generate_launch_description():
    namespace = LaunchConfiguration("namespace")
    return LaunchDescription([
        DeclareLaunchArgument("namespace", default_value="/stereo",
                              description="the node's namespace: it reads NS/left/image_rect, ... and writes "
                                          "NS/disparity, NS/depth, ..."),
        DeclareLaunchArgument("params_file", default_value=os.path.join(HERE, "params.yaml"),
                              description="the node's parameters (monsterpp ros2 --write-params FILE)"),
        DeclareLaunchArgument("monsterpp", default_value="monsterpp", description="the monsterpp command"),
        ExecuteProcess(cmd=[LaunchConfiguration("monsterpp"), "ros2", "--ros-args", "-r", ["__ns:=", namespace],
                            "--params-file", LaunchConfiguration("params_file")],
                       output="screen", sigterm_timeout="30"),
    ])
