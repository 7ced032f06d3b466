from glob import glob

from setuptools import find_packages
from setuptools import setup

package_name = 'isph_twin'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    # measured dam-break fronts (provenance in isph_twin/data/README.md) and the raw storm
    # records of the bags (isph_twin/data/storms/README.md)
    package_data={package_name: ['data/*.txt', 'data/README.md', 'data/storms/*.*',
                                 'data/storms/*/*.*']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', sorted(glob('config/*.yaml'))),
    ],
    # Loose bounds; exact pins for the dev/CI venv live in requirements.txt.
    # ROS packages (rclpy, *_msgs) come from package.xml / the ROS wheels, not from here.
    install_requires=[
        'setuptools',
        'numpy>=2.0,<2.6',
        'numba>=0.60',
        'scipy>=1.11',
        'pyamg>=5.0',
        'pyyaml',
        'matplotlib',
        'tqdm',
        # storm ensembles (isph-twin ensemble); dask and distributed share their version
        'dask>=2024.1',
        'distributed>=2024.1',
    ],
    zip_safe=True,
    maintainer='isph_twin team',
    maintainer_email='isph-twin@example.org',
    description=('Digital twin of overflow scour behind seawalls: '
                 'stabilized ISPH particle model as a ROS 2 node'),
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    python_requires='>=3.11',
    entry_points={
        'console_scripts': [
            'isph-twin = isph_twin.cli:main',
            # the ROS 2 node; setup.cfg puts scripts in lib/isph_twin, where `ros2 run` looks
            'twin_node = isph_twin.ros.node:main',
        ],
    },
)
