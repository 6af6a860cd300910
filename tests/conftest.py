import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")
os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
# the tests see no node plugins from the user's folder (~/.config/neucomp/nodes); the
# plugin tests point NEUCOMP_NODE_PATH at their own folders
os.environ.setdefault("NEUCOMP_NODE_PATH", "")
