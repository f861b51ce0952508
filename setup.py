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

"""ament_python package setup; also a plain pip package on machines without ROS."""
from glob import glob

from setuptools import find_packages, setup

package_name = 'uav_rl_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'bench']),
    package_data={package_name: ['policies/*.safetensors', 'policies/*.json']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/msg_docs', glob('msg_docs/*.md')),
    ],
    python_requires='>=3.10',
    install_requires=[
        # What the package imports. torch: any build >= 2.2 (a CPU wheel is enough; a
        # CPU-only torch==2.13.0 already installed satisfies this, so pip pulls no CUDA torch).
        'numpy>=1.26',
        'pyyaml>=6',
        'cvxpy>=1.5',
        'gymnasium>=1.0',
        'torch>=2.2',
        'safetensors>=0.4',
        'cyclonedds>=0.10',
        'matplotlib>=3.7',
        'zstandard>=0.21',     # bag/: zstd chunks (rosbag2's default MCAP compression)
        'lz4>=4',              # bag/: lz4 chunks
        'tqdm>=4.60',          # progress bars (progress.py, only on a terminal)
    ],
    extras_require={
        # mcap, mcap_ros2 and rosbags read our files back in the interop tests; SB3 trains on
        # the env; flake8 and pydocstyle are test/test_lint.py's (99 columns, pep257).
        'test': ['pytest>=7', 'pytest-timeout>=2', 'hypothesis>=6', 'rosbags>=0.10', 'mcap>=1.2',
                 'mcap-ros2-support>=0.5', 'stable-baselines3>=2.3',
                 'flake8>=6', 'pydocstyle>=6'],
        'bench': ['stable-baselines3>=2.3', 'mcap>=1.2', 'mcap-ros2-support>=0.5',
                  'rosbags>=0.10'],
    },
    zip_safe=True,
    maintainer='uav_rl_ros maintainers',
    maintainer_email='maintainers@uav-rl-ros.invalid',
    description='UAV trajectory design with deterministic policy gradient, as a ROS 2 node suite.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'uav-rl = uav_rl_ros.__main__:main',
            'sim_node = uav_rl_ros.nodes.entry:sim_node',
            'policy_node = uav_rl_ros.nodes.entry:policy_node',
            'trainer_node = uav_rl_ros.nodes.entry:trainer_node',
            'replay_node = uav_rl_ros.nodes.entry:replay_node',
            'recorder_node = uav_rl_ros.nodes.entry:recorder_node',
        ],
    },
)
