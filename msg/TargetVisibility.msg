# Ground truth of the target fruit's visibility from the current camera pose (simulator only).
# This is the definition of success used by every planner and by evaluation.
Header header                # stamp of the camera frame it was computed for; frame_id = camera optical frame
float32 visible_fraction     # target pixels visible / pixels it would cover with all other objects removed
bool in_frame                # its unoccluded projection lies inside the image with the configured margin
bool ideal_view              # visible_fraction >= threshold and in_frame and distance within range
float32 distance_m           # camera optical centre to target centre
uint32 visible_pixels        # numerator of visible_fraction (at the ground-truth resolution)
uint32 unoccluded_pixels     # denominator of visible_fraction
string crop                  # crop of the target fruit
uint32 scene_seed            # seed of the current scene
