from experiments.malloc import reexec_with_hugetlb

reexec_with_hugetlb()

from experiments.ood_classification.cli import main  # noqa: E402

main()
