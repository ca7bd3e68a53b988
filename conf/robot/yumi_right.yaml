name: yumi_right
