"""Pictures: lane graphs in BEV, overlays in the camera image, prediction pictures, the built-in example scene."""
