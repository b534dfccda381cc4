"""The arms' kinematics and their MuJoCo models: the Katana 6M180 as KNI computes it
(`katana`), the SO-101 (`so101`), and MJCF bodies built from primitives for both (`mjcf`).
Nothing here imports MuJoCo: the models are XML text."""
