//! `Ros2Node`: one ROS 2 node on the configured DDS domain, and the typed publishers and subscriptions
//! the bridge, the telemetry and the simulated robot make from it.
use crate::config::{Qos, Ros2Config};
use crate::msgs::RosMessage;
use crate::Ros2Error;
use ros2_client::{
    Context, ContextOptions, Name, Node, NodeName, NodeOptions, Publisher, QosProfile, Subscription,
};

/// A node and the domain it is on.
pub struct Ros2Node {
    node: Node,
    domain_id: u16,
}

fn create(what: impl Into<String>) -> impl FnOnce(String) -> Ros2Error {
    let what = what.into();
    move |why| Ros2Error::Create { what, why }
}

impl Ros2Node {
    /// A node named by `config.node` (with `name_suffix` appended) on DDS domain `domain_id`.
    pub fn new(config: &Ros2Config, name_suffix: &str, domain_id: u16) -> Result<Self, Ros2Error> {
        let context =
            Context::with_options(ContextOptions::new().domain_id(domain_id)).map_err(|e| {
                create(format!("a DDS participant on domain {domain_id}"))(format!("{e:?}"))
            })?;
        let base = format!("{}{name_suffix}", config.node.name);
        let name = NodeName::new(&config.node.namespace, &base)
            .map_err(|e| create(format!("node '{base}'"))(format!("{e:?}")))?;
        let node = context
            .new_node(name, NodeOptions::new().enable_rosout(false))
            .map_err(|e| create(format!("node '{base}'"))(format!("{e:?}")))?;
        Ok(Ros2Node { node, domain_id })
    }

    pub fn domain_id(&self) -> u16 {
        self.domain_id
    }

    fn topic<M: RosMessage>(
        &mut self,
        topic: &str,
        qos: &QosProfile,
    ) -> Result<ros2_client::dds::rustdds::Topic, Ros2Error> {
        let name =
            Name::parse(topic).map_err(|e| create(format!("topic {topic}"))(format!("{e:?}")))?;
        self.node
            .create_topic(&name, M::type_name(), qos)
            .map_err(|e| {
                create(format!("topic {topic} ({}/{})", M::TYPE.0, M::TYPE.1))(format!("{e:?}"))
            })
    }

    /// A publisher of `M` on `topic`.
    pub fn publisher<M: RosMessage>(
        &mut self,
        topic: &str,
        qos: QosProfile,
    ) -> Result<Publisher<M>, Ros2Error> {
        let t = self.topic::<M>(topic, &qos)?;
        self.node
            .create_publisher(&t, Some(qos))
            .map_err(|e| create(format!("a publisher on {topic}"))(format!("{e:?}")))
    }

    /// A subscription to `M` on `topic`.
    pub fn subscription<M: RosMessage>(
        &mut self,
        topic: &str,
        qos: QosProfile,
    ) -> Result<Subscription<M>, Ros2Error> {
        let t = self.topic::<M>(topic, &qos)?;
        self.node
            .create_subscription(&t, Some(qos))
            .map_err(|e| create(format!("a subscription to {topic}"))(format!("{e:?}")))
    }

    /// `publisher` with a configured QoS group.
    pub fn publisher_qos<M: RosMessage>(
        &mut self,
        topic: &str,
        qos: Qos,
    ) -> Result<Publisher<M>, Ros2Error> {
        self.publisher(topic, qos.profile())
    }

    /// `subscription` with a configured QoS group.
    pub fn subscription_qos<M: RosMessage>(
        &mut self,
        topic: &str,
        qos: Qos,
    ) -> Result<Subscription<M>, Ros2Error> {
        self.subscription(topic, qos.profile())
    }
}
