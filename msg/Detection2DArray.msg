# The detections in one camera image, best score first.
Header header          # the image's header (stamp and camera frame), copied
uint32 image_width     # size of the image the boxes refer to
uint32 image_height
Detection2D[] detections
