# One detected object in an image (Debian has no vision_msgs; this is the part of its
# Detection2D that harvest_view_planning needs).
string class_name    # "fruit"
float32 score        # confidence in [0, 1]; the shipped detector is trained to report the fruit's visible fraction
float32 x_min        # box in pixels of the image in the array's header: (0, 0) = the image's top-left corner,
float32 y_min        #   (width, height) its bottom-right corner; pixel (u, v) spans [u, u+1) x [v, v+1)
float32 x_max
float32 y_max
