# Copyright 2026 uav_rl_ros maintainers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""launch_testing test of ``tracking.launch.py`` (the ROS way to test a launch file):
one lockstep episode flown by the launched sim_node and policy_node, every process
ending with code 0. Needs launch_testing and the package installed in a sourced
workspace (``colcon build``); skipped elsewhere. Run: ``launch_test
test/integration/test_launch_tracking.py``; under pytest it runs only where launch_testing's
pytest plugin loads (Jazzy's declares the py.path hook arguments that pytest 8.1 removed)."""

import os
import tempfile
import unittest

import pytest

launch_testing = pytest.importorskip('launch_testing', reason='launch_testing not installed')
ament_index = pytest.importorskip('ament_index_python.packages',
                                  reason='ament_index_python not installed')
try:
    SHARE = ament_index.get_package_share_directory('uav_rl_ros')
except ament_index.PackageNotFoundError:
    pytest.skip('uav_rl_ros is not installed in a sourced workspace', allow_module_level=True)

import launch  # noqa: E402
from launch.launch_description_sources import PythonLaunchDescriptionSource  # noqa: E402
import launch_testing.actions  # noqa: E402
import launch_testing.asserts  # noqa: E402


@pytest.fixture(autouse=True)
def _needs_the_launch_testing_plugin(request):
    """Without launch_testing's pytest plugin (``-p no:launch_testing``) pytest would
    call the test methods below as plain unittest methods, without ``proc_output``."""
    if not request.config.pluginmanager.hasplugin('launch_testing'):
        pytest.skip('the launch_testing pytest plugin is not loaded (-p no:launch_testing; '
                    "Jazzy's does not load under pytest >= 8.1); run: launch_test "
                    'test/integration/test_launch_tracking.py')


@pytest.mark.launch_test
def generate_test_description():
    params = os.path.join(tempfile.mkdtemp(), 'sim_node.yaml')
    with open(params, 'w') as f:
        f.write('/sim_node:\n  ros__parameters:\n    episodes: 1\n    slot_rate: 0.0\n'
                '    exit_when_done: true\n')
    tracking = launch.actions.IncludeLaunchDescription(
        PythonLaunchDescriptionSource(os.path.join(SHARE, 'launch', 'tracking.launch.py')),
        launch_arguments={'sim_node_params': params}.items())
    return launch.LaunchDescription([tracking, launch_testing.actions.ReadyToTest()]), {}


class TestTrackingRun(unittest.TestCase):

    def test_an_episode_is_flown(self, proc_output):
        proc_output.assertWaitFor('episode 0: J = ', timeout=120)
        proc_output.assertWaitFor('all 1 episodes done', timeout=30)


@launch_testing.post_shutdown_test()
class TestTrackingExit(unittest.TestCase):

    def test_every_node_exits_cleanly(self, proc_info, proc_output):
        launch_testing.asserts.assertExitCodes(proc_info)
        for io in proc_output:
            self.assertNotIn('Traceback', io.text.decode(errors='replace'))
