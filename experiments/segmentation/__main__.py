from experiments.segmentation.cli import main

main()
