from liom_msgs_py.publishers import Incarnations


def test_a_new_source_is_one_new_incarnation_and_late_messages_of_the_old_one_are_not() -> None:
    incarnations = Incarnations()
    assert not incarnations.observe('a')  # the first one seen
    assert not incarnations.observe('a')
    assert incarnations.observe('b')  # the restarted node's first message
    assert not incarnations.observe('b')
    assert not incarnations.observe('a')  # a message of the old one still in flight
    assert incarnations.incarnation == 1
    assert incarnations.observe('c')
    assert incarnations.incarnation == 2


def test_a_publisher_without_an_id_reports_nothing() -> None:
    incarnations = Incarnations()
    assert not incarnations.observe('')
    assert not incarnations.observe('')
    assert incarnations.incarnation == 0
