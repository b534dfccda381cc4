"""The backends behind the seams (`jaxcur.robot.seams`): the MuJoCo stand-in (`sim`, the
only module that imports MuJoCo), a Katana through KNI (`katana`), an OpenCV camera."""
