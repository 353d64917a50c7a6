name: coffee
num_stages: 3
# stage 3 variant: "above_button" (paper: gripper within 5 cm above the button) or "pressed"
final_stage: above_button
