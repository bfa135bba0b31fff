"""The shipped UR5 config with rigid joints (``plant.elastic_joints: false``): the realistic drive chain
without the gears' springs, the plant the rigid laws' tests were measured on."""

from stoftsmc_daemon.config import load_config_data, merge, parse_config
from tests.helpers.configs import UR5


def rigid_ur5(**plant):
    data = merge(load_config_data(UR5), {"plant": {"elastic_joints": False, **plant}})
    return parse_config(data, str(UR5))
