<?xml version="1.0"?>
<!-- RetryUntilSuccessful: attempts in all; an attempt that failed after RUNNING is retried
     in the same tick in BT.CPP. -->
<!-- plan: tick tick tick tick tick tick tick tick tick tick -->
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Fallback name="outer">
      <RetryUntilSuccessful name="three_tries" num_attempts="3">
        <Q_RFRFRF name="open_door"/>
      </RetryUntilSuccessful>
      <RetryUntilSuccessful name="instant" num_attempts="2">
        <Q_FF name="ping"/>
      </RetryUntilSuccessful>
      <RetryUntilSuccessful name="forever" num_attempts="-1">
        <Q_RFFRS name="call_help"/>
      </RetryUntilSuccessful>
    </Fallback>
  </BehaviorTree>
</root>
